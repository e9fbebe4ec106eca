name: dumbbell-on-parabola
title: Dumbbell with both ends on a parabola
description: >
  Two point masses joined by a massless rod of length l, each sliding on the wire y = k x**2 under gravity.
coordinates: [x1, y1, x2, y2]
units: {x1: m, y1: m, x2: m, y2: m, t: s}
parameters:
  m1: {value: 0.43, unit: kg, description: first mass}
  m2: {value: 0.71, unit: kg, description: second mass}
  k: {value: 1.3, unit: 1/m, description: curvature of the parabola}
  l: {value: 0.57, unit: m, description: rod length}
  g: {value: 9.81, unit: m/s^2, description: gravity}
mu: 0.1
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: g*(m1*y1 + m2*y2)
constraints:
  - y1 = k*x1**2
  - y2 = k*x2**2
  - (x1 - x2)**2 + (y1 - y2)**2 = l**2
independent: [x1]
