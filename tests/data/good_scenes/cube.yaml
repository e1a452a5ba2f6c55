# A 0.2 m ice cube from a mesh file (path relative to this file) above a water pool.
name: ice_cube
domain: {lo: [0, 0, 0], hi: [0.5, 0.5, 0.5]}
spacing: 1e-2
time: {frames: 5, max_dt: 1e-3}
objects:
  - name: cube
    kind: ice
    mesh: ../meshes/cube.obj
    scale: 0.2
    position: [0.25, 0.25, 0.3]
    temperature: -5
  - kind: solid
    primitive: {type: box, size: [0.5, 0.5, 0.05]}
    position: [0.25, 0.25, 0.025]
water_blocks:
  - {lo: [0, 0, 0.05], hi: [0.5, 0.5, 0.15], temperature: 30}
