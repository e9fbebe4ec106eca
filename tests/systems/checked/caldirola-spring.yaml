name: damped-pendulum-mu
title: Pendulum on a spring track damped through exp(mu t), polar with constraint
coordinates: [r, th]
parameters:
  m: 0.55
  l: 0.9
  g: 9.81
mu: 0.37
kinetic: m*(dot(r)**2 + r**2*dot(th)**2)/2
potential: -m*g*r*cos(th)
constraints:
  - r = l
initial:
  th: 1.0
