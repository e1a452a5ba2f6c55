time:
  fps: 30
  frames: 10
  fps: 60
