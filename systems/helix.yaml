name: bead-on-helix
title: Bead sliding down a helical wire
description: >
  A bead of mass m slides without friction on the helix x = R cos(z/c), y = R sin(z/c) with a
  vertical axis, under gravity. The two constraints are linear in x and y but not polynomial in z;
  the reduced motion is uniformly accelerated along the wire, which the closed form shows.
coordinates: [x, y, z]
units: {x: m, y: m, z: m, t: s}
parameters:
  m: {value: 0.2, unit: kg, description: mass of the bead}
  R: {value: 0.5, unit: m, description: radius of the helix}
  c: {value: 0.1, unit: m/rad, description: "pitch of the helix over 2 pi"}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - x = R*cos(z/c)
  - y = R*sin(z/c)
initial:
  z: 1.0
draw:
  # From the side (x, z) on the left, from above (x, y) on the right.
  points:
    side: [x, z]
    axis: [3*R, 0]
    top: [3*R + x, y]
  shapes:
    - {ring: axis, radius: R}
    - trace: side
    - mass: [side, top]
