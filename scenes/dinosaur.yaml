# The paper's Fig. 3: an ice dinosaur on two 0 degC supports melting in warm air.
# Run it:  icemelt run            (this is the default scene)
name: dinosaur
description: >
  An ice dinosaur (scenes/meshes/dinosaur.obj, made by make_dinosaur.py) standing on
  a support under its feet and leaning forward on its arms, which rest on a second
  support; both supports are held at 0 degC. Air at 10 degC fills the room, whose
  walls are held at 10 degC, and a heater in front of the sculpture keeps the air over
  its chest, neck and head at 70 degC and blows it at the ice. The ice is a rigid
  body: thin parts melt first, the half facing the heater faster than the far half,
  and when the arms are gone it loses its balance (docs/validation.md). The air is
  physical (density, heat capacity, conductivity, with the boundary-layer model of
  docs/model.md), and the ice takes in the room's thermal radiation; the one visual setting is heat.melt_speedup: the ice needs 4 x 10^4
  times less energy to warm and melt than real ice, so 4 s of air motion show about
  two days of melting. Spacing 1.3 cm: 5 109 ice particles, the arms four
  and five across.
domain:
  lo: [-0.44, -0.15, 0.0]
  hi: [0.44, 0.15, 0.55]
  wall_temperature: 10.0
spacing: 0.013
time:
  duration: 4.0
  fps: 30
  # Courant number 0.55 (the default is 0.4): the step is the sound speed's, and this
  # scene's melt and events are the same at either (docs/validation.md), in 27 % fewer steps
  cfl: 0.55
heat:
  melt_speedup: 40000.0
air:
  enabled: true
  temperature: 10.0
radiation:
  # the ice exchanges thermal radiation with the 10 degC room (and the 0 degC supports
  # it faces): about 45 W/m^2 into ice at 0 degC (docs/model.md, "Thermal radiation")
  enabled: true
objects:
  - name: dinosaur
    kind: ice
    mesh: meshes/dinosaur.obj
    position: [0.0, 0.0, 0.1]
    temperature: -5.0
  - name: hind_support
    kind: solid
    primitive: {type: box, size: [0.16, 0.2, 0.1]}
    position: [-0.09, 0.0, 0.05]
    temperature: 0.0
    fixed_temperature: true
  - name: front_support
    kind: solid
    primitive: {type: box, size: [0.1, 0.18, 0.18]}
    position: [0.22, 0.0, 0.09]
    temperature: 0.0
    fixed_temperature: true
emitters:
  - name: heater
    region: {type: box, lo: [0.19, -0.1, 0.2], hi: [0.36, 0.1, 0.44]}
    temperature: 70.0
    velocity: [-0.6, 0.0, 0.0]
    relax_time: 0.05
rigid:
  enabled: true
render:
  # A preview video that costs a fraction of the simulation on a CPU (docs/performance.md):
  # 480 x 270 at 4 samples per pixel, denoised, every second frame (output.every).
  # Final pictures: the command the run prints last (icemelt render RUN_DIR ...).
  mode: path
  resolution: [480, 270]
  spp: 4
  denoise_quality: balanced
  camera:
    position: [0.25, -1.25, 0.5]
    look_at: [0.0, 0.0, 0.25]
    fov: 36.0
output:
  every: 2
  export: [npz]
