spacing: 0
