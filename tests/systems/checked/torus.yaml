name: torus-particle
title: Particle on a torus, coordinates rho phi z with one constraint
coordinates: [rho, phi, z]
parameters:
  m: 1.3
  a: 0.9
  b: 0.31
  g: 9.81
kinetic: m*(dot(rho)**2 + rho**2*dot(phi)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - (rho - a)**2 + z**2 = b**2
initial:
  rho: 1.1
  dot(phi): 1.7
