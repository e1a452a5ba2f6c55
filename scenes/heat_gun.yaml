# A heat gun blows hot air at an ice block (the paper's Fig. 2b emitter).
name: heat_gun
description: >
  An emitter on the left heats the air in its nozzle to 150 degC and pushes it at
  3 m/s toward an ice block at -2 degC resting on the floor. Hot air has a lower rest
  density (eq. 5) and rises as it goes. The ice needs 2000 times less energy
  to melt than real ice (heat.melt_speedup); the air is physical, so the jet cools
  where it meets the ice.
  The gun runs for the first 2 s of the 3 s. The block stays in place while it melts.
domain:
  lo: [0.0, 0.0, 0.0]
  hi: [0.6, 0.3, 0.36]
spacing: 0.02
time:
  duration: 3.0
  fps: 30
heat:
  melt_speedup: 2000.0
air:
  enabled: true
  temperature: 20.0
objects:
  - name: block
    kind: ice
    primitive: {type: box, size: [0.12, 0.12, 0.12]}
    position: [0.42, 0.16, 0.06]
    temperature: -2.0
emitters:
  - name: gun
    region: {type: box, lo: [0.04, 0.12, 0.04], hi: [0.12, 0.2, 0.12]}
    temperature: 150.0
    velocity: [3.0, 0.0, 0.0]
    relax_time: 0.02
    schedule: [[0.0, 2.0]]
