objects:
  kind: ice
