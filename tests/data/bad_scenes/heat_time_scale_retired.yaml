domain: {lo: [0, 0, 0], hi: [1, 1, 1]}
spacing: 0.05
heat:
  time_scale: 8000.0
