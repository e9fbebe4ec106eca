name: bead-on-rotating-wire
title: Bead on a straight wire rotating uniformly in a horizontal plane
description: >
  A bead of mass m slides without friction on a straight wire that turns with constant angular
  velocity omega about a vertical axis through one end. In polar coordinates (r, phi) the
  constraint phi = omega*t depends explicitly on time; its multiplier is the torque the wire
  applies.
coordinates: [r, phi]
units: {r: m, phi: rad, t: s}
parameters:
  m: {value: 0.1, unit: kg, description: mass of the bead}
  omega: {value: 2.0, unit: rad/s, description: angular velocity of the wire}
mu: 0.1
kinetic: m*(dot(r)**2 + r**2*dot(phi)**2)/2
constraints:
  - phi = omega*t
initial:
  r: 0.1
  dot(r): 0
draw:
  # Seen from above; the bead runs out along the wire exponentially fast, so keep --t-end short (about 2).
  points:
    axis: [0, 0]
    bead: [r*cos(phi), r*sin(phi)]
  shapes:
    - line: [axis, bead]
    - trace: bead
    - mass: bead
