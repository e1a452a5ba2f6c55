spacing: 0.02
colour: blue
