name: double-pendulum-angles
title: Double pendulum in angles with definitions, unequal
coordinates: [a1, a2]
parameters:
  m1: 0.83
  m2: 0.41
  l1: 0.74
  l2: 0.52
  g: 9.81
definitions:
  x1: l1*sin(a1)
  y1: -l1*cos(a1)
  x2: x1 + l2*sin(a2)
  y2: y1 - l2*cos(a2)
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: m1*g*y1 + m2*g*y2
initial:
  a1: 0.6
  a2: -0.3
