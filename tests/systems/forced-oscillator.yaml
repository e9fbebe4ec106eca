name: forced-oscillator
title: Undamped mass on a spring driven by a periodic force
description: >
  A mass m on a spring of stiffness k, driven by the force F*cos(w*t) and written with the
  driving in the potential. At mu = 0 its natural frequency is sqrt(k/m) = 2 rad/s: driven at
  w = 2 the response grows without bound and there is no periodic orbit, at every other w there
  is one. A test file for a Floquet sweep with a value that must fail.
coordinates: [x]
units: {x: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass}
  k: {value: 4.0, unit: N/m, description: stiffness of the spring}
  F: {value: 0.5, unit: N, description: amplitude of the driving force}
  w: {value: 1.0, unit: rad/s, description: angular frequency of the driving}
mu: 0
kinetic: m*dot(x)**2/2
potential: k*x**2/2 - F*x*cos(w*t)
initial:
  x: 0
