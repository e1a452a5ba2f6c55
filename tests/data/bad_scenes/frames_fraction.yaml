time: {frames: 2.5}
