spacing: 0.02
on: 3
