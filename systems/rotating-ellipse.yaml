name: bead-on-rotating-ellipse
title: Bead on an elliptic wire turning in its own plane
description: >
  A bead of mass m slides without friction on an elliptic wire with semi-axes a and b, which turns
  with constant angular velocity w about its centre, in its own vertical plane. In the fixed
  Cartesian coordinates (x, y) of the bead (y up) the wire's own coordinates u, v are a rotation by
  w t, and the wire's shape u**2/a**2 + v**2/b**2 = 1 is a nonlinear, time-dependent constraint; its
  multiplier is the wire's normal force.
coordinates: [x, y]
units: {x: m, y: m, t: s}
parameters:
  m: {value: 0.2, unit: kg, description: mass of the bead}
  a: {value: 0.7, unit: m, description: semi-axis of the wire along its own u axis}
  b: {value: 0.4, unit: m, description: semi-axis of the wire along its own v axis}
  w: {value: 1.3, unit: rad/s, description: angular velocity of the wire}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
definitions:
  u: x*cos(w*t) + y*sin(w*t)
  v: -x*sin(w*t) + y*cos(w*t)
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - u**2/a**2 + v**2/b**2 = 1
initial:
  x: 0.7
draw:
  points:
    centre: [0, 0]
    e1: [a*cos(w*t), a*sin(w*t)]
    e2: [-b*sin(w*t), b*cos(w*t)]
    e3: [-a*cos(w*t), -a*sin(w*t)]
    e4: [b*sin(w*t), -b*cos(w*t)]
    bead: [x, y]
  shapes:
    - path: [e1, e2, e3, e4, e1]
    - trace: bead
    - mass: bead
