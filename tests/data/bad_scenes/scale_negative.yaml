objects:
  - kind: ice
    primitive: {type: sphere, radius: 0.1}
    scale: -2
