name: heavy-symmetric-top
title: Heavy symmetric top in Euler angles
coordinates: [ph, th, ps]
parameters:
  I1: 0.013
  I3: 0.0071
  M: 0.47
  l: 0.093
  g: 9.81
kinetic: I1*(dot(th)**2 + dot(ph)**2*sin(th)**2)/2 + I3*(dot(ps) + dot(ph)*cos(th))**2/2
potential: M*g*l*cos(th)
initial:
  th: 0.43
  dot(ps): 61.0
  dot(ph): 1.1
