objects:
  - kind: ice
    mesh: ../meshes
