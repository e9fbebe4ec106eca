name: chain5-cartesian
title: Five-link Cartesian pendulum, 10 coordinates 5 constraints (15 unknowns)
coordinates: [x1, y1, x2, y2, x3, y3, x4, y4, x5, y5]
parameters:
  m1: 0.9
  m2: 0.7
  m3: 0.6
  m4: 0.5
  m5: 0.4
  l1: 0.5
  l2: 0.45
  l3: 0.4
  l4: 0.35
  l5: 0.3
  g: 9.81
kinetic: (m1*(dot(x1)**2 + dot(y1)**2) + m2*(dot(x2)**2 + dot(y2)**2) + m3*(dot(x3)**2 + dot(y3)**2) + m4*(dot(x4)**2 + dot(y4)**2) + m5*(dot(x5)**2 + dot(y5)**2))/2
potential: g*(m1*y1 + m2*y2 + m3*y3 + m4*y4 + m5*y5)
constraints:
  - x1**2 + y1**2 = l1**2
  - (x2 - x1)**2 + (y2 - y1)**2 = l2**2
  - (x3 - x2)**2 + (y3 - y2)**2 = l3**2
  - (x4 - x3)**2 + (y4 - y3)**2 = l4**2
  - (x5 - x4)**2 + (y5 - y4)**2 = l5**2
initial:
  x1: 0.3
  x2: 0.5
  x3: 0.6
  x4: 0.7
  x5: 0.8
