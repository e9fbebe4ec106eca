name: pendulum-with-drag
title: Cartesian pendulum with linear air drag (a non-conservative force)
description: >
  The simple pendulum x^2 + y^2 = l^2 with a drag force -c*v on the bob, given as the
  generalized forces Q_x = -c*dot(x), Q_y = -c*dot(y) under `forces:`. They enter the
  equations as exp(mu*t)*Q_i, so drag (rate c/m) and the time parameter mu add up to one
  damping. The multiplier (the rod tension is -2*l*lambda_1) is that of the drag-free pendulum
  in the same state, because drag is perpendicular to the rod.
coordinates: [x, y]
units: {x: m, y: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l: {value: 1.0, unit: m, description: length of the rod}
  c: {value: 0.2, unit: kg/s, description: drag coefficient}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = l**2
forces:
  x: -c*dot(x)
  y: -c*dot(y)
initial:
  x: 0.8
  dot(x): 0
draw:
  points: {pivot: [0, 0], bob: [x, y]}
  shapes:
    - trace: bob
    - rod: [pivot, bob]
    - mass: bob
