objects:
  - kind: ice
    primitive: {type: sphere, radius: -1}
