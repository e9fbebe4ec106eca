name: block-on-accelerated-wedge
title: Block sliding on a frictionless wedge that is pushed with constant acceleration
description: >
  A block of mass m slides on the face of a wedge of angle beta. The wedge is pushed to the right
  with a constant acceleration a, so the constraint that keeps the block on its face moves in time.
  x and y are the block's horizontal and vertical positions in the ground frame.
coordinates: [x, y]
units: {x: m, y: m, t: s}
independent: [x]
parameters:
  m: {value: 1.0, unit: kg, description: mass of the block}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
  beta: {value: 0.5235987755982988, unit: rad, description: angle of the wedge}
  a: {value: 2.0, unit: m/s^2, description: acceleration of the wedge}
mu: 0.1
definitions:
  X: a*t**2/2
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - y = (x - X)*tan(beta)
initial:
  x: 2
  dot(x): 0
