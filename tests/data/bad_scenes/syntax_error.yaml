spacing: 0.02
time:
  fps: [30, 60
  frames: 3
