# An ice cube in a tank of warm water, air above.
name: ice_cube_in_water
description: >
  An 8 cm ice cube at -10 degC held in the middle of a tank of water at 25 degC with
  air above. Cold melt water is denser than the warm water around it only in a real
  fluid with a thermal expansion coefficient (not modelled for water): here it mixes
  by conduction and the flow the melting sets up. The ice needs 500 times less energy
  to warm and melt than real ice (heat.melt_speedup); water and air are physical. The cube stays in place while it melts (floating comes with rigid
  bodies).
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [0.3, 0.3, 0.34]
spacing: 0.02
time:
  duration: 3.0
  fps: 30
heat:
  melt_speedup: 500.0
air:
  enabled: true
  temperature: 20.0
objects:
  - name: cube
    kind: ice
    primitive: {type: box, size: [0.08, 0.08, 0.08]}
    position: [0.16, 0.16, 0.14]
    temperature: -10.0
water_blocks:
  - lo: [0.0, 0.0, 0.0]
    hi: [0.3, 0.3, 0.22]
    temperature: 25.0
