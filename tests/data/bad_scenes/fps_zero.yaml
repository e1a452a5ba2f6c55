time: {fps: 0}
