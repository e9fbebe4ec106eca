name: double-atwood-machine
title: Double Atwood machine with two massive pulleys
description: >
  A fixed pulley A (moment of inertia IA, radius rA) carries a rope with the mass m1 on one side
  and a movable pulley B (mass mB, moment of inertia IB, radius rB) on the other; over B runs a
  second rope with the masses m2 and m3. The four heights y1, yB, y2, y3 are tied by the two rope
  lengths, both linear constraints; the pulleys turn with the rope without slipping, so their
  angular velocities are dot(y1)/rA and (dot(y2) - dot(yB))/rB. Two degrees of freedom remain.
coordinates: [y1, yB, y2, y3]
parameters:
  m1: {value: 3.0, description: mass on the fixed pulley's left rope (kg)}
  mB: {value: 0.5, description: mass of the movable pulley B (kg)}
  m2: {value: 1.0, description: first mass on the movable pulley (kg)}
  m3: {value: 1.5, description: second mass on the movable pulley (kg)}
  IA: {value: 0.02, description: moment of inertia of the fixed pulley A (kg m^2)}
  rA: {value: 0.1, description: radius of the fixed pulley A (m)}
  IB: {value: 0.01, description: moment of inertia of the movable pulley B (kg m^2)}
  rB: {value: 0.08, description: radius of the movable pulley B (m)}
  l1: {value: 2.0, description: "length of the first rope, less the part on pulley A (m)"}
  l2: {value: 1.5, description: "length of the second rope, less the part on pulley B (m)"}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
mu: 0.05
kinetic: >
  m1*dot(y1)**2/2 + mB*dot(yB)**2/2 + m2*dot(y2)**2/2 + m3*dot(y3)**2/2
  + IA*(dot(y1)/rA)**2/2 + IB*((dot(y2) - dot(yB))/rB)**2/2
potential: g*(m1*y1 + mB*yB + m2*y2 + m3*y3)
constraints:
  - y1 + yB = -l1
  - (y2 - yB) + (y3 - yB) = -l2
initial:
  y1: -1.0
  y2: -1.8
draw:
  # Pulley A's centre is at height 0; m1 hangs on its left, pulley B on its right, m2 and m3 from B.
  points:
    axle_a: [0, 0]
    a_left: [-rA, 0]
    a_right: [rA, 0]
    mass1: [-rA, y1]
    axle_b: [rA, yB]
    b_left: [rA - rB, yB]
    b_right: [rA + rB, yB]
    mass2: [rA - rB, y2]
    mass3: [rA + rB, y3]
  shapes:
    - string: [a_left, mass1]
    - string: [a_right, axle_b]
    - string: [b_left, mass2]
    - string: [b_right, mass3]
    - {circle: axle_a, radius: rA, angle: -y1/rA}
    - {circle: axle_b, radius: rB, angle: -(y2 - yB)/rB}
    - mass: [mass1, mass2, mass3]
