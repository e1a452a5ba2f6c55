objects:
  - kind: ice
    mesh: ../meshes/cube.obj
    primitive: {type: sphere, radius: 0.1}
