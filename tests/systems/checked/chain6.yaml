name: triple-cartesian
title: Triple pendulum in Cartesian coordinates, 6 unknowns 3 constraints
coordinates: [x1, y1, x2, y2, x3, y3]
parameters:
  m1: 0.9
  m2: 0.6
  m3: 0.45
  l1: 0.7
  l2: 0.55
  l3: 0.4
  g: 9.81
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2 + m3*(dot(x3)**2 + dot(y3)**2)/2
potential: g*(m1*y1 + m2*y2 + m3*y3)
constraints:
  - x1**2 + y1**2 = l1**2
  - (x2 - x1)**2 + (y2 - y1)**2 = l2**2
  - (x3 - x2)**2 + (y3 - y2)**2 = l3**2
initial:
  x1: 0.3
  x2: 0.6
  x3: 0.7
