name: dumbbell-on-parabola
title: Dumbbell with both ends on a parabola
description: >
  Two point masses joined by a massless rod of length l, each sliding on the wire y = k x**2 under gravity.
coordinates: [x1, y1, x2, y2]
parameters:
  m1: {value: 0.43, description: first mass}
  m2: {value: 0.71, description: second mass}
  k: {value: 1.3, description: curvature of the parabola}
  l: {value: 0.57, description: rod length}
  g: {value: 9.81, description: gravity}
mu: 0.1
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: g*(m1*y1 + m2*y2)
constraints:
  - y1 = k*x1**2
  - y2 = k*x2**2
  - (x1 - x2)**2 + (y1 - y2)**2 = l**2
independent: [x1]
