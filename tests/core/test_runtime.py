"""Importing icemelt starts nothing and prints nothing; runtime.init picks backends."""
import subprocess
import sys

import pytest

from icemelt import runtime


def test_import_is_silent_and_starts_nothing():
    code = ("import icemelt, icemelt.sim.solver, icemelt.app.cli, icemelt.scene\n"
            "from icemelt import runtime\n"
            "assert runtime.current() is None, 'taichi was started on import'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    assert "Taichi" not in r.stderr


def test_init_reports_cpu_backend():
    info = runtime.current()
    assert info is not None and info.arch in ("x64", "arm64")
    assert info.threads >= 1


def test_unknown_arch_is_refused():
    with pytest.raises(ValueError, match="unknown arch"):
        runtime.init("tpu")


def test_auto_never_picks_vulkan():
    assert runtime.default_arch() in ("cpu", "cuda", "metal")
