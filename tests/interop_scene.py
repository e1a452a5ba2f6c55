"""The small scene the interop tests (USD, VTK, Blender) run: ice, water and a solid
support in a box, about 400 particles, 3 frames."""

SCENE = """\
name: interop
domain: {lo: [0, 0, 0], hi: [0.3, 0.2, 0.3]}
spacing: 0.03
time: {frames: 3, fps: 30}
objects:
  - {name: cube, kind: ice, primitive: {type: box, size: [0.09, 0.09, 0.09]},
     position: [0.2, 0.1, 0.2], temperature: -5}
  - {name: block, kind: solid, primitive: {type: box, size: [0.09, 0.12, 0.06]},
     position: [0.2, 0.1, 0.04]}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.12, 0.2, 0.15]}
"""
