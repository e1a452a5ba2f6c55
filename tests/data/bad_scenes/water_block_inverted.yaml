water_blocks:
  - {lo: [0, 0, 0.5], hi: [1, 1, 0.1]}
