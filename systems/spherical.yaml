name: spherical-pendulum
title: Spherical pendulum in Cartesian coordinates
description: >
  A point mass m on a massless rod of length l pivoting freely about the origin in all
  directions, in the Cartesian coordinates x, y (horizontal) and z (vertical, up) of the bob
  with the single constraint x^2 + y^2 + z^2 = l^2. The multiplier is the rod tension divided
  by -2*l; a sideways initial velocity gives the precessing, rosette-like orbits.
coordinates: [x, y, z]
units: {x: m, y: m, z: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the bob}
  l: {value: 1.0, unit: m, description: length of the rod}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - x**2 + y**2 + z**2 = l**2
initial:
  x: 0.5
  y: 0
  z: -0.8660254037844386
  dot(x): 0
  dot(y): 1.5
draw:
  # Two projections side by side: from the side (x, z) on the left, from above (x, y) on the right.
  points:
    pivot: [0, 0]
    side: [x, z]
    axis: [3*l, 0]
    top: [3*l + x, y]
  shapes:
    - trace: top
    - rod: [pivot, side]
    - rod: [axis, top]
    - mass: [side, top]
