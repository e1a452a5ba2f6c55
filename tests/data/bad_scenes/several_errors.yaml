spacing: -1
time: {fps: 0}
colour: blue
