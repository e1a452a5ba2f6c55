objects:
  - kind: ice
    mesh: ../good_scenes/cube.yaml
