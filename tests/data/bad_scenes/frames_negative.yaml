time: {frames: -5}
