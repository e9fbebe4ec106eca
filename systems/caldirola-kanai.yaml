name: caldirola-kanai
title: Caldirola-Kanai oscillator (damped harmonic oscillator, no constraints)
description: >
  A mass m on a spring of stiffness k with no constraint at all. The Lagrangian
  (m*dot(x)^2/2 - k*x^2/2)*exp(mu*t) is the Caldirola-Kanai one: its Euler-Lagrange equation
  is the damped oscillator ddot(x) = -mu*dot(x) - (k/m)*x, so mu plays the role of a damping
  rate, and as mu -> 0 it becomes the undamped oscillator.
coordinates: [x]
units: {x: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass}
  k: {value: 4.0, unit: N/m, description: stiffness of the spring}
mu: 0.3
kinetic: m*dot(x)**2/2
potential: k*x**2/2
initial:
  x: 1.0
  dot(x): 0
draw:
  # The spring is fixed to a wall 1.5 to the left of the equilibrium x = 0 and to the left face of the block.
  points:
    wall_top: [-1.5, 0.3]
    wall_bottom: [-1.5, -0.3]
    anchor: [-1.5, 0]
    mass: [x, 0]
    face: [x - 0.2, 0]
  shapes:
    - path: [wall_top, wall_bottom]
    - spring: [anchor, face]
    - {rectangle: mass, width: 0.4, height: 0.3}
