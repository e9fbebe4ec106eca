name: spherical-cart
title: Spherical pendulum in Cartesian coordinates
coordinates: [x, y, z]
parameters:
  m: 0.7
  l: 1.3
  g: 9.81
mu: 0.07
kinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - x**2 + y**2 + z**2 = l**2
initial:
  x: 0.5
  y: 0.2
  dot(y): 1.1
