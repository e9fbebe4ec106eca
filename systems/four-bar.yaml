name: four-bar-linkage
title: Four-bar linkage of uniform rods in a vertical plane
description: >
  A closed kinematic loop: a crank of length a turns about the ground pivot at the origin, a
  rocker of length c about the ground pivot at (d, 0), and a coupler of length b joins the crank
  pin to the rocker pin (y up, angles from the x axis, counter-clockwise). All three moving links
  are uniform rods with mass, so each has the moment of inertia m L^2/12 about its centre; gravity
  acts on all of them and the pin joints are frictionless. The three angles are tied by the two
  loop-closure constraints (the x and y components of the loop a + b = d + c), which leaves one
  degree of freedom, the crank angle theta1. The lengths satisfy Grashof's condition with the crank
  shortest (a + b < c + d), so this is a crank-rocker: the crank can turn all the way round while
  the rocker swings, and the coupler never lines up with the rocker, so the loop closure can be
  solved for theta2 and theta3 at every crank angle: theta1 is the independent coordinate (the
  rocker angle theta3 would not do, as it turns back at the ends of its swing). The initial
  theta2, theta3 close the loop with the rocker pin above the line from the crank pin to the
  ground pivot at (d, 0); the mirrored assembly below it is the other solution.
coordinates: [theta1, theta2, theta3]
units: {theta1: rad, theta2: rad, theta3: rad, t: s}
independent: [theta1]
parameters:
  a: {value: 0.31, unit: m, description: length of the crank}
  b: {value: 1.07, unit: m, description: length of the coupler}
  c: {value: 0.83, unit: m, description: length of the rocker}
  d: {value: 0.9, unit: m, description: distance between the two ground pivots}
  m1: {value: 0.4, unit: kg, description: mass of the crank}
  m2: {value: 1.1, unit: kg, description: mass of the coupler}
  m3: {value: 0.7, unit: kg, description: mass of the rocker}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  xb: a*cos(theta1)
  yb: a*sin(theta1)
  xc: xb + b*cos(theta2)/2
  yc: yb + b*sin(theta2)/2
# The coupler's kinetic energy is m2 (|velocity of its centre|^2 + b^2 dot(theta2)^2/12)/2, written out.
kinetic: >
  m1*a**2*dot(theta1)**2/6 + m2*(a**2*dot(theta1)**2 + a*b*cos(theta1 - theta2)*dot(theta1)*dot(theta2)
  + b**2*dot(theta2)**2/3)/2 + m3*c**2*dot(theta3)**2/6
potential: g*(m1*yb/2 + m2*yc + m3*c*sin(theta3)/2)
constraints:
  - xb + b*cos(theta2) = d + c*cos(theta3)
  - yb + b*sin(theta2) = c*sin(theta3)
initial:
  theta1: 1.1
  theta2: 0.5256787627343973
  theta3: 1.3692574172434544
  dot(theta1): 4.0
draw:
  points:
    ground1: [0, 0]
    ground2: [d, 0]
    crankpin: [xb, yb]
    rockerpin: [d + c*cos(theta3), c*sin(theta3)]
    coupler: [xc, yc]
  shapes:
    - path: [ground1, ground2]
    - trace: coupler  # the coupler curve of its centre
    - rod: [ground1, crankpin]
    - rod: [crankpin, rockerpin]
    - rod: [ground2, rockerpin]
    - {ring: ground1, radius: 0.03}
    - {ring: ground2, radius: 0.03}
