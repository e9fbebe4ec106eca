name: pendulum-oscillating-support
title: Pendulum whose support oscillates vertically
description: >
  A point mass m on a rod of length l whose pivot is driven up and down, at height
  a*cos(nu*t), in the Cartesian coordinates x (horizontal) and y (vertical, up) of the bob. The
  one constraint x^2 + (y - a*cos(nu*t))^2 = l^2 depends explicitly on time. Driven fast
  enough (a*nu > sqrt(2*g*l)) the inverted position becomes stable: Kapitza's pendulum.
coordinates: [x, y]
units: {x: m, y: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l: {value: 0.5, unit: m, description: length of the rod}
  a: {value: 0.05, unit: m, description: amplitude of the support's motion}
  nu: {value: 200.0, unit: rad/s, description: angular frequency of the support's motion}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  h: a*cos(nu*t)
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + (y - h)**2 = l**2
initial:
  x: 0.1
  y: 0.53989794855663561
  dot(x): 0
draw:
  # The support moves on a short vertical rail; at nu = 200 rad/s it shakes faster than the frames.
  points:
    rail_top: [0, 2*a]
    rail_bottom: [0, -2*a]
    support: [0, h]
    bob: [x, y]
  shapes:
    - path: [rail_top, rail_bottom]
    - rod: [support, bob]
    - mass: bob
