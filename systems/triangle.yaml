name: rigid-triangle
title: Rigid triangle of three point masses in a vertical plane
description: >
  Three point masses at the corners of a rigid triangle of massless rods (side lengths a, b, c)
  move in a vertical plane under gravity; the first corner is tied to the origin by a spring of
  stiffness k. Six Cartesian coordinates and three rod-length constraints leave three degrees of
  freedom: the position of the first corner and the angle of the triangle.
coordinates: [x1, y1, x2, y2, x3, y3]
units: {x1: m, y1: m, x2: m, y2: m, x3: m, y3: m, t: s}
parameters:
  m1: {value: 1.0, unit: kg, description: mass at the first corner}
  m2: {value: 1.5, unit: kg, description: mass at the second corner}
  m3: {value: 2.0, unit: kg, description: mass at the third corner}
  a: {value: 1.0, unit: m, description: "side from the first to the second corner"}
  b: {value: 1.1, unit: m, description: "side from the first to the third corner"}
  c: {value: 1.2, unit: m, description: "side from the second to the third corner"}
  k: {value: 20.0, unit: N/m, description: "stiffness of the spring at the first corner"}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.1
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2 + m3*(dot(x3)**2 + dot(y3)**2)/2
potential: g*(m1*y1 + m2*y2 + m3*y3) + k*(x1**2 + y1**2)/2
constraints:
  - (x2 - x1)**2 + (y2 - y1)**2 = a**2
  - (x3 - x1)**2 + (y3 - y1)**2 = b**2
  - (x3 - x2)**2 + (y3 - y2)**2 = c**2
initial:
  x1: 0
  y1: 0
  x2: 1.0
  y2: 0
  x3: 0.385
  y3: 1.0304246697357358
draw:
  points:
    anchor: [0, 0]
    corner1: [x1, y1]
    corner2: [x2, y2]
    corner3: [x3, y3]
  shapes:
    - trace: corner1
    - spring: [anchor, corner1]
    - rod: [corner1, corner2]
    - rod: [corner1, corner3]
    - rod: [corner2, corner3]
    - mass: [corner1, corner2, corner3]
