name: block-on-accelerated-wedge
title: Block sliding on a frictionless wedge that is pushed with constant acceleration
description: >
  A block of mass m slides on the face of a wedge of angle beta. The wedge is pushed to the right
  with a constant acceleration a, so the constraint that keeps the block on its face moves in time.
  x and y are the block's horizontal and vertical positions in the ground frame.
coordinates: [x, y]
independent: [x]
parameters:
  m: {value: 1.0, description: mass of the block (kg)}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
  beta: {value: 0.5235987755982988, description: angle of the wedge (rad)}
  a: {value: 2.0, description: acceleration of the wedge (m/s^2)}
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
