objects:
  - kind: ice
    mesh: no_such_mesh.obj
