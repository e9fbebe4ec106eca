name: hyperbola-bead
title: Bead on the hyperbola y = c sqrt(1 + x^2/b^2) with a spring to the origin
coordinates: [x, y]
parameters:
  m: 0.33
  b: 0.7
  c: 0.41
  k: 2.3
  g: 9.81
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y + k*(x**2 + y**2)/2
constraints:
  - y = c*sqrt(1 + x**2/b**2)
initial:
  x: 0.9
