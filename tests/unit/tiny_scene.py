"""The smallest water scene the CLI and hardening tests run (a few dozen particles)."""

TINY = """\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.2, 0.2, 0.2]}
spacing: 0.04
time: {frames: 2, fps: 30}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.1, 0.2, 0.1]}
"""
