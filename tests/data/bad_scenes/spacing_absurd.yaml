spacing: 1e9
