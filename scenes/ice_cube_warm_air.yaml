# An ice cube on a 0 degC stone slab in a warm room.
name: ice_cube_warm_air
description: >
  A 12 cm ice cube at -5 degC on a stone slab held at 0 degC, in air at 30 degC whose
  walls are held at 30 degC. The air is physical; the ice needs 10^4 times less
  energy to warm and melt than real ice (heat.melt_speedup), so a few seconds show
  hours of melting. Cold air flows down its sides; edges and corners melt first; melt
  water runs down onto the slab. The cube stays in place while it melts.
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [0.4, 0.4, 0.4]
  wall_temperature: 30.0
spacing: 0.02
time:
  duration: 4.0
  fps: 30
heat:
  melt_speedup: 10000.0
air:
  enabled: true
  temperature: 30.0
objects:
  - name: cube
    kind: ice
    primitive: {type: box, size: [0.12, 0.12, 0.12]}
    position: [0.2, 0.2, 0.1]
    temperature: -5.0
  - name: slab
    kind: solid
    primitive: {type: box, size: [0.2, 0.2, 0.04]}
    position: [0.2, 0.2, 0.02]
    temperature: 0.0
    fixed_temperature: true
