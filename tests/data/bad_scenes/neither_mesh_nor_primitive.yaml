objects:
  - kind: ice
    position: [0.5, 0.5, 0.5]
