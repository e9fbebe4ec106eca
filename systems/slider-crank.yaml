name: slider-crank
title: Driven slider-crank with a pendulum on its slider
description: >
  A crank of radius r turns about the origin at the constant angular velocity omega (its angle is
  omega*t, y up). A uniform connecting rod of length l and mass mr (moment of inertia mr l^2/12
  about its centre) joins the crank pin to a slider of mass ms that runs without friction along
  the horizontal line y = e; phi is the rod's angle from the x axis and x the slider's position.
  The two loop-closure constraints (the crank pin, the rod and the slider close the loop) contain
  omega*t, so they depend on time, and they fix phi and x at every instant. The one degree of
  freedom is a pendulum hung from the slider: a bob of mass mb on a massless rod of length L at the
  angle psi from the downward vertical. The energies write the rod from the crank pin, so the
  constraints close the loop at the slider's pin and the multipliers are minus the rod's force on
  the slider (times exp(mu t)); the torque that keeps the crank turning follows from them, as
  torque * omega = -exp(-mu t) (lambda_1 df_1/dt + lambda_2 df_2/dt).
coordinates: [phi, x, psi]
units: {phi: rad, x: m, psi: rad, t: s}
independent: [psi]
parameters:
  r: {value: 0.12, unit: m, description: radius of the crank}
  l: {value: 0.47, unit: m, description: length of the connecting rod}
  e: {value: 0.035, unit: m, description: height of the slider's line above the crank axis}
  omega: {value: 4.3, unit: rad/s, description: angular velocity of the crank}
  mr: {value: 0.6, unit: kg, description: mass of the connecting rod}
  ms: {value: 0.9, unit: kg, description: mass of the slider}
  mb: {value: 0.35, unit: kg, description: mass of the pendulum bob}
  L: {value: 0.28, unit: m, description: length of the pendulum}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  xp: r*cos(omega*t)
  yp: r*sin(omega*t)
  xr: xp + l*cos(phi)/2
  yr: yp + l*sin(phi)/2
  xm: x + L*sin(psi)
  ym: e - L*cos(psi)
kinetic: >
  mr*(dot(xr)**2 + dot(yr)**2)/2 + mr*l**2*dot(phi)**2/24 + ms*dot(x)**2/2
  + mb*(dot(xm)**2 + dot(ym)**2)/2
potential: g*(mr*yr + mb*ym)
constraints:
  - xp + l*cos(phi) = x
  - yp + l*sin(phi) = e
initial:
  phi: asin(e/l)
  x: r + sqrt(l**2 - e**2)
  psi: 0.4
draw:
  points:
    axis: [0, 0]
    crankpin: [xp, yp]
    slider: [x, e]
    bob: [xm, ym]
    rail1: [-r, e]
    rail2: [r + l + L, e]
  shapes:
    - path: [rail1, rail2]
    - trace: [crankpin, bob]
    - {ring: axis, radius: r}
    - rod: [axis, crankpin]
    - rod: [crankpin, slider]
    - rod: [slider, bob]
    - mass: [slider, bob]
