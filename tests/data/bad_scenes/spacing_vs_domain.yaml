domain: {lo: [0, 0, 0], hi: [1, 1, 1]}
spacing: 0.5
