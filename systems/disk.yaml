name: disk-on-incline
title: Disk of mass m and radius R rolling down an inclined plane without slipping
description: >
  The worked example of the paper: y is the distance travelled down the incline, theta the
  rotation angle of the disk; rolling without slipping ties them by y = R*theta.
coordinates: [y, theta]
units: {y: m, theta: rad, t: s}
parameters:
  m: {value: 1.0, unit: kg, description: mass of the disk}
  R: {value: 0.5, unit: m, description: radius of the disk}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
  alpha: {value: 0.5235987755982988, unit: rad, description: angle of the incline}
mu: 0.1
kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/4
potential: -m*g*y*sin(alpha)
constraints:
  - y = R*theta
initial:
  theta: 0
  dot(theta): 0
draw:
  # The incline goes down to the right at alpha; the centre stands R above the contact point.
  points:
    top: [0, 0]
    foot: [cos(alpha), -sin(alpha)]
    centre: [y*cos(alpha) + R*sin(alpha), -y*sin(alpha) + R*cos(alpha)]
  shapes:
    - line: [top, foot]
    - {circle: centre, radius: R, angle: pi/2 - theta}
  view: {follow: centre, width: 8*R}
