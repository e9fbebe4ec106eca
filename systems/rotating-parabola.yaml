name: bead-on-rotating-parabola
title: Bead on a parabolic wire rotating about its vertical axis
description: >
  A bead of mass m slides without friction on the wire z = k r**2, which turns with constant
  angular velocity omega about the vertical z axis. In cylindrical coordinates (r, phi, z) the
  shape of the wire is a nonlinear constraint and its rotation phi = omega*t a time-dependent one;
  the multipliers are the wire's normal force and the torque that keeps it turning.
coordinates: [r, phi, z]
units: {r: m, phi: rad, z: m, t: s}
parameters:
  m: {value: 0.1, unit: kg, description: mass of the bead}
  k: {value: 2.0, unit: 1/m, description: "curvature of the parabola z = k r^2"}
  omega: {value: 5.0, unit: rad/s, description: angular velocity of the wire}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: m*(dot(r)**2 + r**2*dot(phi)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - z = k*r**2
  - phi = omega*t
initial:
  r: 0.3
  dot(r): 0
draw:
  # Left: the plane of the wire, turning with it (the bead at r, z on z = k*r^2).
  # Right: seen from above, where the bead circles with the wire.
  points:
    bead: [r, z]
    axis: [1.5, 0.36*k/2]
    top: [1.5 + r*cos(phi), 0.36*k/2 + r*sin(phi)]
  shapes:
    - {curve: [s, k*s**2], s: [-0.6, 0.6]}
    - trace: top
    - rod: [axis, top]
    - mass: [bead, top]
