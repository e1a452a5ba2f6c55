# An ice cube on a 0 degC stone slab in a warm room.
name: ice_cube_warm_air
description: >
  A 12 cm ice cube at -5 degC on a stone slab held at 0 degC, in air at 30 degC whose
  walls are held at 30 degC. The same visual heat settings as the dinosaur: heat flows
  10^4 times faster than the air moves, air conducts like well-mixed air near a
  surface (0.25 W/(m K)) and holds heat like a large room. Edges and corners melt
  first; melt water runs down onto the slab. The cube stays in place while it melts.
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [0.4, 0.4, 0.4]
  wall_temperature: 30.0
spacing: 0.02
time:
  duration: 4.0
  fps: 30
heat:
  time_scale: 10000.0
air:
  enabled: true
  temperature: 30.0
materials:
  air: {density: 1.293, viscosity: 1.7e-5, conductivity: 0.25, heat_capacity: 1.0e6}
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
