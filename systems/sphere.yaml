name: sphere-on-incline
title: Solid sphere rolling down an inclined plane without slipping
description: >
  A uniform solid ball of mass m and radius R (moment of inertia 2*m*R^2/5) rolls down an
  incline of angle alpha; y is the distance travelled, theta the rotation angle, y = R*theta.
  It accelerates at 5*g*sin(alpha)/7, faster than the disk and the hoop, and the friction
  force (the multiplier) is -2*m*g*sin(alpha)*exp(mu*t)/7.
coordinates: [y, theta]
units: {y: m, theta: rad, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the sphere}
  R: {value: 0.1, unit: m, description: radius of the sphere}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
  alpha: {value: 0.5235987755982988, unit: rad, description: angle of the incline}
mu: 0.1
kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/5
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
    - {circle: centre, radius: R, angle: pi/2 - theta}
  view: {follow: centre, width: 8*R}
