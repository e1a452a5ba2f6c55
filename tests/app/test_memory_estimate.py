"""``icemelt check``'s peak-memory estimate against the measured peak of the same run.

The run goes in a child process whose peak resident memory is its ``VmHWM`` in
/proc, read until it exits, once with path-traced pictures and once without: the
estimate must be within 2x of each peak, and its path tracer's share within 2x of
the difference between the two peaks. (Not ``os.wait4``'s ``ru_maxrss``: Linux counts
in it the memory of the process that forked the child, here a test worker of a
gigabyte or more.)
"""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from icemelt.app import cli

ROOT = Path(__file__).resolve().parents[2]

SCENE = """\
name: mem
domain: {lo: [0, 0, 0], hi: [0.4, 0.3, 0.3]}
spacing: 0.01
time: {frames: 1, fps: 60}
heat: {enabled: false}
objects:
  - {kind: ice, primitive: {type: box, size: [0.1, 0.1, 0.1]}, position: [0.3, 0.15, 0.05]}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.15, 0.3, 0.2]}
render: {mode: MODE, resolution: [320, 180], spp: 2}
"""


def _estimate(capsys, scene: Path) -> float:
    assert cli.main(["check", str(scene)]) == 0
    out = capsys.readouterr().out
    return float(re.search(r"^memory: ([\d.]+) MB peak estimated", out, re.M).group(1))


def _hwm_kb(pid: int) -> int:
    """The process's peak resident memory so far (kB), 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def _measured_peak_mb(scene: Path, out: Path) -> float:
    """Peak resident memory (MB) of ``icemelt run scene`` in a child process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "icemelt", "run", str(scene), "--out",
                             str(out), "-q", "--arch", "cpu"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0
    try:
        while proc.poll() is None:
            peak = max(peak, _hwm_kb(proc.pid))
            time.sleep(0.02)
        _, err = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    return peak * 1024 / 1e6


@pytest.mark.slow
def test_check_estimates_the_peak_memory_within_a_factor_two(tmp_path, capsys):
    est, peak = {}, {}
    for mode in ("none", "path"):
        scene = tmp_path / f"{mode}.yaml"
        scene.write_text(SCENE.replace("MODE", mode))
        est[mode] = _estimate(capsys, scene)
        peak[mode] = _measured_peak_mb(scene, tmp_path / f"out_{mode}")
    for mode in est:
        assert 0.5 < est[mode] / peak[mode] < 2.0, (est, peak)
    renderer_est = est["path"] - est["none"]
    renderer_peak = peak["path"] - peak["none"]
    assert renderer_peak > 0 and 0.5 < renderer_est / renderer_peak < 2.0, (est, peak)
