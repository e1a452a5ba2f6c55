gravity: [0, -9.81]
