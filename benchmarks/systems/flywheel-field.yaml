name: flywheel-pendulum-in-field
title: Cartesian pendulum with a flywheel on its rod, in a time-dependent horizontal field
description: >
  A bob of mass m at (x, y) and a second mass m2 at the middle of the rod, with a flywheel of
  moment of inertia J turning with the rod (angle atan2(x, -y), written through a definition);
  a horizontal force q*E0*cos(nu*t) acts on the bob. Benchmark row of issue 12.
coordinates: [x, y]
parameters:
  m: {value: 1.0, description: mass of the bob (kg)}
  m2: {value: 0.5, description: mass at the middle of the rod (kg)}
  J: {value: 0.1, description: moment of inertia of the flywheel (kg m^2)}
  l: {value: 1.0, description: length of the rod (m)}
  q: {value: 0.1, description: charge of the bob (C)}
  E0: {value: 5.0, description: amplitude of the field (V/m)}
  nu: {value: 2.0, description: angular frequency of the field (rad/s)}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
mu: 0.05
definitions:
  theta: atan2(x, -y)
kinetic: m*(dot(x)**2 + dot(y)**2)/2 + m2*(dot(x)**2 + dot(y)**2)/8 + J*dot(theta)**2/2
potential: g*(m + m2/2)*y - q*E0*cos(nu*t)*x
constraints:
  - x**2 + y**2 = l**2
initial:
  x: 0.5
