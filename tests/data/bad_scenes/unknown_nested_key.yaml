objects:
  - kind: ice
    primitive: {type: sphere, radius: 0.1}
  - kind: ice
    primitive: {type: box, size: [0.1, 0.1, 0.1]}
    colour: red
