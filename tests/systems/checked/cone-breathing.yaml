name: breathing-cone
title: Particle inside a cone whose half-angle oscillates
coordinates: [rho, phi, z]
parameters:
  m: 0.45
  a0: 0.61
  eps: 0.13
  nu: 2.3
  g: 9.81
mu: 0.04
kinetic: m*(dot(rho)**2 + rho**2*dot(phi)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - rho = z*tan(a0*(1 + eps*sin(nu*t)))
independent: [z, phi]
initial:
  z: 0.8
  dot(phi): 2.9
