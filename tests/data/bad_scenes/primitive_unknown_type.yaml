objects:
  - kind: ice
    primitive: {type: cone, radius: 0.1}
