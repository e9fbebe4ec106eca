name: cart-pendulum-damped
title: Cart with pendulum, viscous damping on the cart and at the pivot, Cartesian bob
coordinates: [X, x, y]
parameters:
  M: 1.9
  m: 0.37
  l: 0.58
  c: 0.43
  cp: 0.021
  k: 3.1
  g: 9.81
mu: 0.0
kinetic: M*dot(X)**2/2 + m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y + k*X**2/2
constraints:
  - (x - X)**2 + y**2 = l**2
forces:
  X: -c*dot(X)
initial:
  X: 0.1
  x: 0.35
