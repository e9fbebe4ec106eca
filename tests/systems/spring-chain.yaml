name: spring-chain
title: Five-link chain whose masses are pulled towards a wall by springs
description: >
  Five point masses m on massless rods of length l, in the Cartesian coordinates of the masses
  (y up), the first rod hanging from the origin. Each mass is tied by a horizontal spring of
  stiffness k (natural length zero, sliding freely up and down the wall) to the wall x = i*l,
  so the chain rests bent, neither hanging nor straight. The initial state (three links straight
  down, the last two folded back up) is far from that equilibrium: a test of the equilibrium search.
coordinates: [x1, y1, x2, y2, x3, y3, x4, y4, x5, y5]
units: {x1: m, y1: m, x2: m, y2: m, x3: m, y3: m, x4: m, y4: m, x5: m, y5: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of each bob}
  l: {value: 1.0, unit: m, description: length of each rod}
  k: {value: 40.0, unit: N/m, description: stiffness of each spring}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: >
  m*(dot(x1)**2 + dot(y1)**2 + dot(x2)**2 + dot(y2)**2 + dot(x3)**2 + dot(y3)**2
  + dot(x4)**2 + dot(y4)**2 + dot(x5)**2 + dot(y5)**2)/2
potential: >
  m*g*(y1 + y2 + y3 + y4 + y5)
  + k*((x1 - l)**2 + (x2 - 2*l)**2 + (x3 - 3*l)**2 + (x4 - 4*l)**2 + (x5 - 5*l)**2)/2
constraints:
  - x1**2 + y1**2 = l**2
  - (x2 - x1)**2 + (y2 - y1)**2 = l**2
  - (x3 - x2)**2 + (y3 - y2)**2 = l**2
  - (x4 - x3)**2 + (y4 - y3)**2 = l**2
  - (x5 - x4)**2 + (y5 - y4)**2 = l**2
initial:
  x1: 0
  y1: -1
  x2: 0
  y2: -2
  x3: 0
  y3: -3
  x4: 0.6
  y4: -2.2
  x5: 1.2
  y5: -1.4
