name: pendulum-varying-length
title: Pendulum whose length is driven in time
description: >
  A point mass m hangs on a string pulled through a hole at the pivot so that its length is
  l(t) = l0*(1 + epsilon*sin(nu*t)), a prescribed, time-dependent constraint on the polar
  radius r. The angle phi is measured from the downward vertical. Pumping the length at twice
  the natural frequency (nu near 2*sqrt(g/l0)) is the swing's parametric resonance. The
  multiplier is the string force, which also does work on the mass.
coordinates: [r, phi]
units: {r: m, phi: rad, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l0: {value: 1.0, unit: m, description: mean length of the string}
  epsilon: {value: 0.1, unit: 1, description: relative amplitude of the length modulation}
  nu: {value: 6.26, unit: rad/s, description: angular frequency of the length modulation}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: m*(dot(r)**2 + r**2*dot(phi)**2)/2
potential: -m*g*r*cos(phi)
constraints:
  - r = l0*(1 + epsilon*sin(nu*t))
initial:
  phi: 0.2
  dot(phi): 0
draw:
  points: {pivot: [0, 0], bob: [r*sin(phi), -r*cos(phi)]}
  shapes:
    - trace: bob
    - string: [pivot, bob]
    - mass: bob
