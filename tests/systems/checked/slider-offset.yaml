name: slider-crank-offset
title: Slider-crank with offset, free crank with flywheel
coordinates: [th, ph, xs]
parameters:
  r: 0.12
  L: 0.41
  e: 0.035
  I: 0.02
  ms: 0.9
  mc: 0.3
  k: 40.0
  x0: 0.45
kinetic: I*dot(th)**2/2 + mc*L**2*dot(ph)**2/6 + ms*dot(xs)**2/2
potential: k*(xs - x0)**2/2
constraints:
  - r*cos(th) + L*cos(ph) = xs
  - r*sin(th) + e = L*sin(ph)
independent: [th]
initial:
  th: 0.7
