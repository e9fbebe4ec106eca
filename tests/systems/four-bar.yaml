name: four-bar-test
title: Four-bar linkage with uniform rods (budget test)
description: >
  Crank th1 (length a), coupler th2 (length b), rocker th3 (length c) on a ground link d, closed by two
  trigonometric loop-closure constraints; uniform rods with inertia under gravity. Its explicit solve is
  estimated under EXPLICIT_MAX_TERMS but does not finish in reasonable time: the budget must fall back.
coordinates: [th1, th2, th3]
units: {th1: rad, th2: rad, th3: rad, t: s}
parameters:
  m1: {value: 0.37, unit: kg, description: crank mass}
  m2: {value: 0.83, unit: kg, description: coupler mass}
  m3: {value: 0.61, unit: kg, description: rocker mass}
  a: {value: 0.31, unit: m, description: crank length}
  b: {value: 0.87, unit: m, description: coupler length}
  c: {value: 0.63, unit: m, description: rocker length}
  d: {value: 0.72, unit: m, description: ground length}
  g: {value: 9.81, unit: m/s^2, description: gravity}
mu: 0.1
kinetic: >
  m1*a**2*dot(th1)**2/6 + m3*c**2*dot(th3)**2/6
  + m2*(a**2*dot(th1)**2 + b**2*dot(th2)**2/4 + a*b*dot(th1)*dot(th2)*cos(th1 - th2))/2
  + m2*b**2*dot(th2)**2/24
potential: g*(m1*a*sin(th1)/2 + m2*(a*sin(th1) + b*sin(th2)/2) + m3*c*sin(th3)/2)
constraints:
  - a*cos(th1) + b*cos(th2) - c*cos(th3) - d = 0
  - a*sin(th1) + b*sin(th2) - c*sin(th3) = 0
