name: pendulum-with-circling-pivot
title: Pendulum whose pivot moves uniformly on a circle
description: >
  A bob of mass m on a massless rod of length l, written in Cartesian coordinates (y up), hangs
  from a pivot that is driven around a vertical circle of radius a with angular velocity omega.
  The rod-length constraint depends on time and is nonlinear in the coordinates.
coordinates: [x, y]
units: {x: m, y: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l: {value: 1.0, unit: m, description: length of the rod}
  a: {value: 0.1, unit: m, description: radius of the pivot's circle}
  omega: {value: 3.0, unit: rad/s, description: angular velocity of the pivot}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  u: x - a*cos(omega*t)
  w: y - a*sin(omega*t)
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - u**2 + w**2 = l**2
initial:
  x: 0.6
draw:
  points:
    centre: [0, 0]
    pivot: [a*cos(omega*t), a*sin(omega*t)]
    bob: [x, y]
  shapes:
    - {ring: centre, radius: a}  # the pivot's circle
    - trace: bob
    - rod: [pivot, bob]
    - mass: bob
