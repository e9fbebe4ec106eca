name: disk-on-incline
title: Disk of mass m and radius R rolling down an inclined plane without slipping
description: >
  The worked example of the paper: y is the distance travelled down the incline, theta the
  rotation angle of the disk; rolling without slipping ties them by y = R*theta.
coordinates: [y, theta]
parameters:
  m: {value: 1.0, description: mass of the disk (kg)}
  R: {value: 0.5, description: radius of the disk (m)}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
  alpha: {value: 0.5235987755982988, description: angle of the incline (rad)}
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
