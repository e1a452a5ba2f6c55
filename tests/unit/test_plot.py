"""``icemelt plot RUN_DIR``: PNG plots of log.jsonl (icemelt.io.plots)."""
from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from icemelt import cli
from icemelt.io.plots import SIZE_PX, plot_records

NAMES = ["melted_fraction.png", "thermal_energy.png", "mean_temperature.png", "counts.png",
         "stage_times.png"]


def _records(n=5):
    return [{"frame": i, "time": i / 30, "counts": {"water": 10, "air": 5, "ice": 8 - i, "solid": 0},
             "melted_fraction": i / 10, "thermal_energy": 1e5 + i,
             "mean_temperature": {"water": 20.0, "air": 30.0, "ice": -5.0 + i, "solid": None},
             "stages": {"neighbors": 1e-3, "density": 2e-3, "output": 0.0}, "wall_time": 0.01}
            for i in range(1, n + 1)]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("icemelt: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_plot_command_writes_valid_pngs(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _records()))
    assert cli.main(["plot", str(run)]) == 0
    assert "5 plots" in capsys.readouterr().out
    assert sorted(p.name for p in (run / "plots").iterdir()) == sorted(NAMES)
    for name in NAMES:
        img = iio.imread(run / "plots" / name)
        assert img.shape[:2] == (SIZE_PX[1], SIZE_PX[0]), name
        assert img.dtype == np.uint8 and img[..., :3].std() > 5  # not a blank picture


def test_missing_keys_leave_plots_out(tmp_path):
    recs = [{"frame": 1, "time": 0.1, "counts": {"water": 3}},
            {"frame": 2, "time": 0.2, "counts": {"water": 3}, "melted_fraction": None}]
    files = plot_records(recs, tmp_path)
    assert [p.name for p in files] == ["counts.png"]


@pytest.mark.parametrize("case", ["no_log", "missing", "empty_log", "garbage_log", "a_file"])
def test_bad_run_dir_exits_2(tmp_path, capsys, case):
    run = tmp_path / "run"
    if case != "missing" and case != "a_file":
        run.mkdir()
    if case == "empty_log":
        (run / "log.jsonl").write_text("")
    if case == "garbage_log":
        (run / "log.jsonl").write_text("{nope\n{\"frame\": 1}\n")
    if case == "a_file":
        run.write_bytes(b"\x00\x01")
    assert cli.main(["plot", str(run)]) == 2
    line = _one_error_line(capsys)
    assert str(run) in line or "run" in line
    assert not (run / "plots").exists() if run.is_dir() else True


def test_rigid_runs_get_body_plots(tmp_path):
    """With bodies in the log: bodies.png (melted fraction + body count) and
    body_heights.png (one line per body index, including one born mid-run)."""
    recs = _records()
    for i, r in enumerate(recs):
        r["bodies"] = 1 if i < 3 else 2
        r["body_ids"] = [0] if i < 3 else [0, 1]
        r["body_positions"] = [[0.0, 0.0, 0.3 - 0.01 * i]] + ([[0.1, 0.0, 0.1]] if i >= 3 else [])
    files = plot_records(recs, tmp_path)
    names = [p.name for p in files]
    assert names[-2:] == ["bodies.png", "body_heights.png"]
    for name in names[-2:]:
        img = iio.imread(tmp_path / name)
        assert img.shape[:2] == (SIZE_PX[1], SIZE_PX[0]) and img[..., :3].std() > 5
    from icemelt.io.plots import _body_heights
    h = _body_heights(recs)
    assert sorted(h) == [0, 1] and len(h[0][0]) == 5 and len(h[1][0]) == 2
    assert h[0][1][-1] == pytest.approx(0.26)
