name: euler-top
title: Heavy symmetric top hanging from its tip, in Euler angles
description: >
  A symmetric top of mass M, moments of inertia I1 (about axes through the fixed tip, normal to
  the symmetry axis) and I3 (about the symmetry axis), with its centre of mass a distance h
  from the tip, in the Euler angles theta (the tilt from the downward vertical), phi (the
  precession) and psi (the spin). It rests hanging straight down at theta = 0, exactly where
  the Euler angles are singular: phi and psi turn about the same axis there.
coordinates: [theta, phi, psi]
units: {theta: rad, phi: rad, psi: rad, t: s}
parameters:
  M: {value: 1.0, unit: kg, description: mass}
  h: {value: 0.2, unit: m, description: distance of the centre of mass from the tip}
  I1: {value: 0.05, unit: kg*m^2, description: moment of inertia about a transverse axis through the tip}
  I3: {value: 0.02, unit: kg*m^2, description: moment of inertia about the symmetry axis}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0
kinetic: I1*(dot(theta)**2 + sin(theta)**2*dot(phi)**2)/2 + I3*(dot(psi) + cos(theta)*dot(phi))**2/2
potential: -M*g*h*cos(theta)
initial:
  theta: 0
  phi: 0
  psi: 0
