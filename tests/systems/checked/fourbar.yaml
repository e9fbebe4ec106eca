name: fourbar-unequal
title: Four-bar linkage with massive links, unequal non-special lengths
coordinates: [t1, t2, t3]
independent: [t1]
parameters:
  a: 0.31
  b: 0.87
  c: 0.62
  d: 0.79
  m1: 0.5
  m2: 1.1
  m3: 0.7
  g: 9.81
definitions:
  xb: a*cos(t1)
  yb: a*sin(t1)
kinetic: m1*a**2*dot(t1)**2/6 + m2*(dot(xb)**2 + dot(yb)**2 + a*b*cos(t1 - t2)*dot(t1)*dot(t2) + b**2*dot(t2)**2/3)/2 + m3*c**2*dot(t3)**2/6
potential: g*(m1*a*sin(t1)/2 + m2*(yb + b*sin(t2)/2) + m3*c*sin(t3)/2)
constraints:
  - xb + b*cos(t2) = d + c*cos(t3)
  - yb + b*sin(t2) = c*sin(t3)
initial:
  t1: 1.3
