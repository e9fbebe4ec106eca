name: double-pendulum-cartesian
title: Double pendulum in Cartesian coordinates
description: >
  Two point masses on massless rods, the first hanging from the origin, the second from the
  first, written in the Cartesian coordinates of both bobs (y up) with two rod-length
  constraints. The definitions give the relative position of the second bob.
coordinates: [x1, y1, x2, y2]
units: {x1: m, y1: m, x2: m, y2: m, t: s}
parameters:
  m1: {value: 1.0, unit: kg, description: mass of the upper bob}
  m2: {value: 1.0, unit: kg, description: mass of the lower bob}
  l1: {value: 1.0, unit: m, description: length of the upper rod}
  l2: {value: 1.0, unit: m, description: length of the lower rod}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  u: x2 - x1
  w: y2 - y1
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: m1*g*y1 + m2*g*y2
constraints:
  - x1**2 + y1**2 = l1**2
  - u**2 + w**2 = l2**2
initial:
  x1: 0.6
  x2: 1.2
draw:
  points: {pivot: [0, 0], bob1: [x1, y1], bob2: [x2, y2]}
  shapes:
    - trace: bob2
    - rod: [pivot, bob1]
    - rod: [bob1, bob2]
    - mass: [bob1, bob2]
