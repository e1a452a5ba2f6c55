objects:
  - kind: ice
    primitive: {type: sphere, radius: 0.1}
    temperature: -300
