objects:
  - kind: lava
    primitive: {type: sphere, radius: 0.1}
