spacing: 0.02
time: {fps: 30}
spacing: 0.01
