# Water at rest in a narrow tank: density should stay at rest density and the
# bottom pressure should settle at rho g H.
name: hydrostatic
description: >
  A 0.4 m deep column of water in a 0.2 m x 0.2 m x 0.6 m tank, 2000 particles at
  2 cm spacing, with extra artificial viscosity so the start-up sloshing dies out
  within a second.
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [0.2, 0.2, 0.6]
spacing: 0.02
time:
  duration: 1.5
  fps: 20
sph:
  artificial_viscosity: 0.2
heat:
  enabled: false   # one temperature everywhere: nothing to conduct
water_blocks:
  - lo: [0.0, 0.0, 0.0]
    hi: [0.2, 0.2, 0.4]
