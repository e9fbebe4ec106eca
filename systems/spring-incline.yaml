name: spring-masses-on-incline
title: Two masses joined by a spring sliding on a smooth incline
description: >
  Two blocks of masses m1 and m2, joined by a spring of stiffness k and natural length L0 that
  lies along the slope, slide without friction on a plane inclined at alpha. Each block has a
  coordinate s_i down the slope and n_i, its height above the plane (perpendicular to it); the
  constraints n_i = 0 hold the blocks on the plane and their multipliers are the normal forces
  of the plane, m_i*g*cos(alpha)*exp(mu*t). The centre of mass accelerates at g*sin(alpha)
  while the blocks oscillate about it at sqrt(k*(m1 + m2)/(m1*m2)).
coordinates: [s1, n1, s2, n2]
units: {s1: m, n1: m, s2: m, n2: m, t: s}
parameters:
  m1: {value: 1.0, unit: kg, description: mass of the upper block}
  m2: {value: 2.0, unit: kg, description: mass of the lower block}
  k: {value: 20.0, unit: N/m, description: stiffness of the spring}
  L0: {value: 0.5, unit: m, description: natural length of the spring}
  alpha: {value: 0.5235987755982988, unit: rad, description: angle of the incline}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
definitions:
  h1: n1*cos(alpha) - s1*sin(alpha)
  h2: n2*cos(alpha) - s2*sin(alpha)
kinetic: m1*(dot(s1)**2 + dot(n1)**2)/2 + m2*(dot(s2)**2 + dot(n2)**2)/2
potential: m1*g*h1 + m2*g*h2 + k*(s2 - s1 - L0)**2/2
constraints:
  - n1 = 0
  - n2 = 0
independent: [s1, s2]
initial:
  s1: 0
  s2: 0.7
draw:
  # s down the slope, n off it; the view follows the centre of mass, which slides at g*sin(alpha).
  points:
    top: [0, 0]
    foot: [cos(alpha), -sin(alpha)]
    block1: [s1*cos(alpha) + n1*sin(alpha), -s1*sin(alpha) + n1*cos(alpha)]
    block2: [s2*cos(alpha) + n2*sin(alpha), -s2*sin(alpha) + n2*cos(alpha)]
    centre: ["(m1*s1 + m2*s2)/(m1 + m2)*cos(alpha)", "-(m1*s1 + m2*s2)/(m1 + m2)*sin(alpha)"]
  shapes:
    - line: [top, foot]
    - spring: [block1, block2]
    - mass: [block1, block2]
  view: {follow: centre, width: 4*L0}
