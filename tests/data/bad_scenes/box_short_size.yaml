objects:
  - kind: ice
    primitive: {type: box, size: [0.1, 0.1]}
