name: quartic-curve
title: Bead on the quartic curve y = c x^4 - d x^2
coordinates: [x, y]
parameters:
  m: 0.6
  c: 1.7
  d: 0.9
  g: 9.81
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - y = c*x**4 - d*x**2
initial:
  x: 0.3
