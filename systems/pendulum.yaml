name: pendulum-cartesian
title: Simple pendulum in Cartesian coordinates
description: >
  A point mass m on a massless rod of length l, written in the Cartesian coordinates x
  (horizontal) and y (vertical, up) of the bob with the holonomic constraint x^2 + y^2 = l^2.
  The rod pulls on the bob with 2*lambda_1*(x, y), so the tension is -2*l*lambda_1; at rest at
  the bottom lambda_1 = -m*g/(2*l).
coordinates: [x, y]
units: {x: m, y: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l: {value: 1.0, unit: m, description: length of the rod}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = l**2
initial:
  x: 0.5
  dot(x): 0
draw:
  points: {pivot: [0, 0], bob: [x, y]}
  shapes:
    - rod: [pivot, bob]
    - mass: bob
