name: kapitza-angle
title: Kapitza pendulum in its angle, positions as definitions using definitions
coordinates: [th]
parameters:
  m: 0.3
  l: 0.45
  A: 0.021
  nu: 93.0
  g: 9.81
definitions:
  yp: A*cos(nu*t)
  x: l*sin(th)
  y: yp - l*cos(th)
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
initial:
  th: 2.9
