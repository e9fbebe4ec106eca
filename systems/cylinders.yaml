name: cylinder-in-cylinder
title: Solid cylinder rolling without slipping inside a fixed hollow cylinder
description: >
  A uniform solid cylinder of mass M and radius a rolls inside a fixed hollow cylinder of radius
  R > a. phi is the angle of the line from the big cylinder's axis to the small one's, from the
  downward vertical, and psi the small cylinder's rotation angle; rolling without slipping is
  the constraint (R - a)*phi + a*psi = 0. Small oscillations have the frequency
  sqrt(2*g/(3*(R - a))), and the multiplier is the friction force at the contact.
coordinates: [phi, psi]
units: {phi: rad, psi: rad, t: s}
parameters:
  M: {value: 1.0, unit: kg, description: mass of the rolling cylinder}
  a: {value: 0.1, unit: m, description: radius of the rolling cylinder}
  R: {value: 1.0, unit: m, description: inner radius of the fixed cylinder}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: M*(R - a)**2*dot(phi)**2/2 + M*a**2*dot(psi)**2/4
potential: -M*g*(R - a)*cos(phi)
constraints:
  - (R - a)*phi + a*psi = 0
independent: [phi]
initial:
  phi: 0.5
  dot(phi): 0
draw:
  # psi is the rolling cylinder's own rotation angle; its marker points at the contact when psi = 0.
  points:
    axis: [0, 0]
    centre: [(R - a)*sin(phi), -(R - a)*cos(phi)]
  shapes:
    - {ring: axis, radius: R}
    - {circle: centre, radius: a, angle: psi - pi/2}
