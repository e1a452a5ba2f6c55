objects:
  - kind: ice
    primitive: {radius: 0.1}
