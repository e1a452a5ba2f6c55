materials:
  water: {density: 0}
