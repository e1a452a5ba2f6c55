gravity: [0, 0, .nan]
