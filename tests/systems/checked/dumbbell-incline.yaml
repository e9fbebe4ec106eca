name: dumbbell-wall
title: Ladder sliding on wall and floor, 5 unknowns 2 constraints, independent given
coordinates: [xa, yb, xc, yc, th]
independent: [th, xc, yc]
parameters:
  m: 2.1
  L: 1.7
  k: 5.3
  g: 9.81
kinetic: m*(dot(xc)**2 + dot(yc)**2)/2 + m*L**2*dot(th)**2/24 + k*dot(xa)**2/100 + k*dot(yb)**2/100
potential: m*g*yc
constraints:
  - xa = xc + L*cos(th)/2
  - yb = yc + L*sin(th)/2
initial:
  th: 0.9
  xc: 0.2
  yc: 0.5
