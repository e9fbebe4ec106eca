name: atwood-machine
title: Atwood machine with a massive pulley
description: >
  Two masses m1 and m2 hang from an inextensible string over a pulley of moment of inertia I
  and radius r. The heights y1, y2 and the pulley angle phi are tied by two constraints: the
  string length and rolling of the string on the pulley.
coordinates: [y1, y2, phi]
units: {y1: m, y2: m, phi: rad, t: s}
parameters:
  m1: {value: 2.0, unit: kg, description: mass on the left}
  m2: {value: 1.0, unit: kg, description: mass on the right}
  I: {value: 0.05, unit: kg*m^2, description: moment of inertia of the pulley}
  r: {value: 0.1, unit: m, description: radius of the pulley}
  ell: {value: 2.0, unit: m, description: "length of the string, less the part on the pulley"}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: m1*dot(y1)**2/2 + m2*dot(y2)**2/2 + I*dot(phi)**2/2
potential: m1*g*y1 + m2*g*y2
constraints:
  - y1 + y2 = -ell
  - y2 + ell/2 = r*phi
initial:
  y2: -1.0
draw:
  # The pulley's centre is at height 0; the string runs down from either side of it.
  points:
    axle: [0, 0]
    left: [-r, 0]
    right: [r, 0]
    mass1: [-r, y1]
    mass2: [r, y2]
  shapes:
    - string: [left, mass1]
    - string: [right, mass2]
    - {circle: axle, radius: r, angle: phi}
    - mass: [mass1, mass2]
