# A water column collapses in a closed tank (the classic dam break).
# Run it:  icemelt run scenes/dam_break.yaml
name: dam_break
description: >
  A 0.4 m x 0.6 m x 0.5 m column of water at 20 degC released at t = 0 in a
  1.6 m x 0.6 m x 0.8 m tank. About 15 000 water particles at 2 cm spacing.
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [1.6, 0.6, 0.8]
spacing: 0.02
time:
  duration: 3.0
  fps: 30
sph:
  artificial_viscosity: 0.02
heat:
  enabled: false   # one temperature everywhere: nothing to conduct
water_blocks:
  - lo: [0.0, 0.0, 0.0]
    hi: [0.4, 0.6, 0.5]
    temperature: 20.0
output:
  export: [npz]
