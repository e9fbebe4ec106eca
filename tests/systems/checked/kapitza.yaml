name: kapitza-cart
title: Pendulum with vertically driven pivot, Cartesian bob
coordinates: [x, y]
parameters:
  m: 0.3
  l: 0.45
  A: 0.021
  nu: 93.0
  g: 9.81
mu: 0.02
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + (y - A*cos(nu*t))**2 = l**2
initial:
  x: 0.2
