name: cart-two-pendulums
title: Cart on a track with two Cartesian pendulums coupled by a spring, plus a free puck on a spring, 8 coordinates, 3 constraints
coordinates: [X, Y, x1, y1, x2, y2, x3, y3]
parameters:
  M: 2.3
  m1: 0.41
  m2: 0.57
  m3: 0.29
  l1: 0.63
  l2: 0.48
  h: 0.37
  k: 6.1
  k3: 3.3
  g: 9.81
kinetic: M*(dot(X)**2 + dot(Y)**2)/2 + m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2 + m3*(dot(x3)**2 + dot(y3)**2)/2
potential: g*(m1*y1 + m2*y2 + m3*y3) + k*(x2 - x1 - h)**2/2 + k3*((x3 - X)**2 + y3**2)/2
constraints:
  - Y = 0
  - (x1 - X)**2 + (y1 - Y)**2 = l1**2
  - (x2 - X - h)**2 + (y2 - Y)**2 = l2**2
initial:
  x1: 0.2
  x2: 0.5
  x3: 0.3
  y3: -0.2
