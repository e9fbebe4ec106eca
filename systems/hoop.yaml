name: hoop-on-incline
title: Thin hoop rolling down an inclined plane without slipping
description: >
  A thin hoop (all its mass m at radius R, moment of inertia m*R^2) rolls down an incline of
  angle alpha. As for the paper's disk, y is the distance travelled down the incline and theta
  the rotation angle, tied by rolling, y = R*theta. Half the energy goes into rotation, so the
  hoop accelerates at g*sin(alpha)/2, slower than the disk (2/3) and the sphere (5/7);
  the multiplier is the friction force at the contact, -m*g*sin(alpha)*exp(mu*t)/2.
coordinates: [y, theta]
units: {y: m, theta: rad, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the hoop}
  R: {value: 0.5, unit: m, description: radius of the hoop}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
  alpha: {value: 0.5235987755982988, unit: rad, description: angle of the incline}
mu: 0.1
kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/2
potential: -m*g*y*sin(alpha)
constraints:
  - y = R*theta
initial:
  theta: 0
  dot(theta): 0
draw:
  # As for the disk: the incline goes down to the right at alpha.
  points:
    top: [0, 0]
    foot: [cos(alpha), -sin(alpha)]
    centre: [y*cos(alpha) + R*sin(alpha), -y*sin(alpha) + R*cos(alpha)]
  shapes:
    - line: [top, foot]
    - {ring: centre, radius: R, angle: pi/2 - theta}
  view: {follow: centre, width: 8*R}
