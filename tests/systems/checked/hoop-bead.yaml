name: hoop-bead-cart
title: Bead on a vertical hoop spinning about its vertical diameter, Cartesian
coordinates: [x, y, z]
units: {x: m, y: m, z: m, t: s}
parameters:
  m: {value: 0.23, unit: kg}
  R: {value: 0.37, unit: m}
  w: {value: 6.3, unit: rad/s}
  g: {value: 9.81, unit: m/s^2}
kinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - x**2 + y**2 + z**2 = R**2
  - x*sin(w*t) - y*cos(w*t) = 0
initial:
  x: 0.2
  y: 0
  z: -0.31128764832546763
  dot(y): 1.26
  dot(x): 0
  dot(z): 0
