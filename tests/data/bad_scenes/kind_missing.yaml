objects:
  - primitive: {type: sphere, radius: 0.1}
