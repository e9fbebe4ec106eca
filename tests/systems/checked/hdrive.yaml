name: horizontal-drive
title: Pendulum with horizontally driven pivot, angle plus pivot coordinate
coordinates: [s, theta]
parameters:
  m: 0.8
  l: 0.63
  B: 0.11
  nu: 3.7
  g: 9.81
definitions:
  xb: s + l*sin(theta)
  yb: -l*cos(theta)
kinetic: m*(dot(xb)**2 + dot(yb)**2)/2
potential: m*g*yb
constraints:
  - s = B*sin(nu*t)
initial:
  theta: 0.4
