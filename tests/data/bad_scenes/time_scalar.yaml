time: 5
