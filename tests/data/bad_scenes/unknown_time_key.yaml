time:
  fsp: 30
