name: double-atwood-machine
title: Double Atwood machine with two massive pulleys
description: >
  A fixed pulley A (moment of inertia IA, radius rA) carries a rope with the mass m1 on one side
  and a movable pulley B (mass mB, moment of inertia IB, radius rB) on the other; over B runs a
  second rope with the masses m2 and m3. The four heights y1, yB, y2, y3 are tied by the two rope
  lengths, both linear constraints; the pulleys turn with the rope without slipping, so their
  angular velocities are dot(y1)/rA and (dot(y2) - dot(yB))/rB. Two degrees of freedom remain.
coordinates: [y1, yB, y2, y3]
units: {y1: m, yB: m, y2: m, y3: m, t: s}
parameters:
  m1: {value: 3.0, unit: kg, description: mass on the fixed pulley's left rope}
  mB: {value: 0.5, unit: kg, description: mass of the movable pulley B}
  m2: {value: 1.0, unit: kg, description: first mass on the movable pulley}
  m3: {value: 1.5, unit: kg, description: second mass on the movable pulley}
  IA: {value: 0.02, unit: kg*m^2, description: moment of inertia of the fixed pulley A}
  rA: {value: 0.1, unit: m, description: radius of the fixed pulley A}
  IB: {value: 0.01, unit: kg*m^2, description: moment of inertia of the movable pulley B}
  rB: {value: 0.08, unit: m, description: radius of the movable pulley B}
  l1: {value: 2.0, unit: m, description: "length of the first rope, less the part on pulley A"}
  l2: {value: 1.5, unit: m, description: "length of the second rope, less the part on pulley B"}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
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
