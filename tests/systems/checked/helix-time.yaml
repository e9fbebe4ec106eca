name: helix-rotating
title: Bead on a helix turning about its axis
coordinates: [r, phi, z]
parameters:
  m: 0.4
  a: 0.6
  p: 0.17
  w: 1.9
  g: 9.81
kinetic: m*(dot(r)**2 + r**2*dot(phi)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - r = a
  - z = p*(phi - w*t)
initial:
  phi: 0.3
