name: rolling-disk-incline
title: Disk with offset mass rolling on an incline, x = R phi
coordinates: [x, phi]
units: {x: m, phi: rad, t: s}
parameters:
  M: {value: 1.7, unit: kg}
  mb: {value: 0.35, unit: kg}
  R: {value: 0.27, unit: m}
  d: {value: 0.13, unit: m}
  al: {value: 0.31, unit: rad}
  g: {value: 9.81, unit: m/s^2}
mu: 0.13
definitions:
  px: x*cos(al) + d*sin(phi)
  py: -x*sin(al) + d*cos(phi)
kinetic: M*dot(x)**2/2 + M*R**2*dot(phi)**2/4 + mb*(dot(px)**2 + dot(py)**2)/2
potential: M*g*(-x*sin(al)) + mb*g*py
constraints:
  - x = R*phi
initial:
  phi: 0.2
