spacing: -0.01
