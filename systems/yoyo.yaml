name: yo-yo
title: Yo-yo unwinding from a string whose upper end is held fixed
description: >
  A yo-yo of mass M, moment of inertia I about its axis, winds its string on an axle of radius
  r. The upper end of the string is held still, so while the yo-yo falls a distance y (measured
  downwards) it turns by theta with y = r*theta. It falls with the constant acceleration
  g/(1 + I/(M*r^2)) and the multiplier is the string tension (with sign), which is smaller than
  the weight.
coordinates: [y, theta]
units: {y: m, theta: rad, t: s}
parameters:
  M: {value: 0.2, unit: kg, description: mass of the yo-yo}
  I: {value: 2.0e-4, unit: kg*m^2, description: moment of inertia about the axle}
  r: {value: 0.01, unit: m, description: radius of the axle the string winds on}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
mu: 0.05
kinetic: M*dot(y)**2/2 + I*dot(theta)**2/2
potential: -M*g*y
constraints:
  - y = r*theta
initial:
  theta: 0
  dot(theta): 0
draw:
  # The string hangs from the hand at x = 0 and leaves the axle (radius r) on its left; the yo-yo's
  # rim is drawn at the radius of a uniform disk of moment of inertia I, sqrt(2*I/M).
  points:
    hand: [0, 0]
    below: [0, -1]
    leaves: [0, -y]
    centre: [r, -y]
  shapes:
    - line: [hand, below]  # a fixed vertical guide: its beads show the fall in the following view
    - string: [hand, leaves]
    - {circle: centre, radius: sqrt(2*I/M), angle: pi/2 - theta}
    - {circle: centre, radius: r}
  view: {follow: centre, width: 8*sqrt(2*I/M)}
