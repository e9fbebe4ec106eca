name: quartic-oval
title: Bead on the quartic oval x^4 + y^4 = a^4
coordinates: [x, y]
parameters:
  m: 0.6
  a: 0.8
  g: 9.81
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**4 + y**4 = a**4
initial:
  x: 0.3
