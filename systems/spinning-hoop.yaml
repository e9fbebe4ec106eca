name: bead-on-spinning-hoop
title: Bead on a vertical hoop spinning about its vertical diameter
description: >
  A bead of mass m slides without friction on a circular hoop of radius R that is driven to
  spin with constant angular velocity omega about its vertical diameter. In spherical
  coordinates (r, theta from the downward vertical, phi the azimuth) two constraints hold: the
  bead stays on the hoop, r = R, and the hoop's plane turns, phi = omega*t (time-dependent).
  The multipliers are the radial force of the hoop and the torque that keeps it spinning. For
  omega^2 > g/R the bottom becomes unstable and the bead settles at cos(theta) = g/(R*omega^2).
coordinates: [r, theta, phi]
units: {r: m, theta: rad, phi: rad, t: s}
parameters:
  m: {value: 0.1, unit: kg, description: mass of the bead}
  R: {value: 0.5, unit: m, description: radius of the hoop}
  omega: {value: 6.0, unit: rad/s, description: angular velocity of the hoop}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.2
kinetic: m*(dot(r)**2 + r**2*dot(theta)**2 + r**2*sin(theta)**2*dot(phi)**2)/2
potential: -m*g*r*cos(theta)
constraints:
  - r = R
  - phi = omega*t
independent: [theta]
initial:
  theta: 0.1
  dot(theta): 0
draw:
  # In the plane of the hoop, which turns with it: the vertical axis and the bead at r, theta.
  points:
    centre: [0, 0]
    axis_top: [0, R]
    axis_bottom: [0, -R]
    bead: [r*sin(theta), -r*cos(theta)]
  shapes:
    - path: [axis_top, axis_bottom]
    - {ring: centre, radius: R}
    - mass: bead
