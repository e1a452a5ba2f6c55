"""The smallest water scene the CLI and hardening tests run (a few dozen particles)."""

TINY = """\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.2, 0.2, 0.2]}
spacing: 0.04
time: {frames: 2, fps: 30}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.1, 0.2, 0.1]}
"""

#: Water and a rigid ice cube with path-traced pictures: a small scene whose run
#: compiles the kernels of every stage (the rigid body's, the path tracer's).
TINY_ICE = """\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.3, 0.2, 0.3]}
spacing: 0.03
time: {frames: 2, fps: 30}
objects:
  - {kind: ice, primitive: {type: box, size: [0.09, 0.09, 0.09]}, position: [0.2, 0.1, 0.1]}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.12, 0.2, 0.15]}
render: {mode: path, resolution: [32, 24], spp: 2}
"""
