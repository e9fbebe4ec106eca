name: atwood-machine-pulley-radius
title: Atwood machine whose pulley has moment of inertia IA and radius rA
description: >
  Two masses m1 and m2 over a pulley of moment of inertia IA and radius rA, the pulley's rotation
  written through the rope's speed, dot(y1)/rA. Benchmark row of issue 12.
coordinates: [y1, y2]
parameters:
  m1: {value: 2.0, description: mass on the left (kg)}
  m2: {value: 1.0, description: mass on the right (kg)}
  IA: {value: 0.05, description: moment of inertia of the pulley (kg m^2)}
  rA: {value: 0.1, description: radius of the pulley (m)}
  l: {value: 2.0, description: "length of the rope, less the part on the pulley (m)"}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
mu: 0.05
kinetic: m1*dot(y1)**2/2 + m2*dot(y2)**2/2 + IA*(dot(y1)/rA)**2/2
potential: g*(m1*y1 + m2*y2)
constraints:
  - y1 + y2 = -l
initial:
  y1: -1.0
