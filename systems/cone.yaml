name: particle-in-cone
title: Particle sliding on the inside of an upright cone
description: >
  A particle of mass m slides without friction on the inner surface of a cone with its vertex
  down and half-opening angle alpha, in cylindrical coordinates (rho, phi, z). The surface is
  the constraint z*tan(alpha) = rho. The surface pushes with lambda_1*(-1, 0, tan(alpha)) in
  (rho, phi, z), a normal force of size lambda_1/cos(alpha). With
  some angular momentum the particle circles between two heights instead of falling to the vertex.
coordinates: [rho, phi, z]
units: {rho: m, phi: rad, z: m, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the particle}
  alpha: {value: 0.7853981633974483, unit: rad, description: half-opening angle of the cone}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: m*(dot(rho)**2 + rho**2*dot(phi)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - z*tan(alpha) = rho
independent: [rho, phi]
initial:
  rho: 1.0
  dot(rho): 0
  dot(phi): 2.5
draw:
  # From the side (x = rho*cos(phi), z) on the left, from above on the right.
  points:
    vertex: [0, 0]
    rim_left: [-2*tan(alpha), 2]
    rim_right: [2*tan(alpha), 2]
    side: [rho*cos(phi), z]
    axis: [5*tan(alpha), 1]
    top: [5*tan(alpha) + rho*cos(phi), 1 + rho*sin(phi)]
  shapes:
    - path: [rim_left, vertex, rim_right]
    - trace: top
    - mass: [side, top]
