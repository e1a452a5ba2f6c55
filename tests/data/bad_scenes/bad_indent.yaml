time:
  fps: 30
 frames: 3
