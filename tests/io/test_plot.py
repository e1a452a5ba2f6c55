"""``icemelt plot RUN_DIR``: PNG plots of log.jsonl (icemelt.io.plots)."""
from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from icemelt.app import cli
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


# ----------------------------------------------------------------- air-temperature slices

SLICE_SCENE = "spacing: 0.1\ndomain:\n  lo: [0.0, 0.0, 0.0]\n  hi: [1.0, 0.4, 1.0]\n"


def _slice_run(tmp_path):
    """A run folder with one particle file on a 0.1 m lattice: air at 10 degC for
    x < 0.5 and 40 degC beyond, an ice block (-5 degC) at 0.3 <= x, z <= 0.5 and a solid
    slab on the floor; the lattice layers are at y = 0.05, 0.15, 0.25, 0.35."""
    from icemelt.io.particles import write_npz
    from icemelt.core.state import KIND_BY_NAME

    run = tmp_path / "run"
    (run / "particles").mkdir(parents=True)
    (run / "scene.yaml").write_text(SLICE_SCENE)
    g = (np.arange(10) + 0.5) * 0.1
    x, y, z = np.meshgrid(g, (np.arange(4) + 0.5) * 0.1, g, indexing="ij")
    x, y, z = x.ravel(), y.ravel(), z.ravel()
    kind = np.full(x.size, KIND_BY_NAME["air"], np.int32)
    kind[(x > 0.3) & (x < 0.5) & (z > 0.3) & (z < 0.5)] = KIND_BY_NAME["ice"]
    kind[z < 0.1] = KIND_BY_NAME["solid"]
    T = np.where(x < 0.5, 10.0, 40.0).astype(np.float32)
    T[kind == KIND_BY_NAME["ice"]] = -5.0
    T[kind == KIND_BY_NAME["air"]] += np.where(y[kind == KIND_BY_NAME["air"]] > 0.3, 7.0, 0.0)
    n = x.size
    arrays = {"x": np.stack([x, y, z], 1).astype(np.float32), "v": np.zeros((n, 3), np.float32),
              "kind": kind, "obj": np.zeros(n, np.int32), "rho": np.ones(n, np.float32),
              "p": np.zeros(n, np.float32), "T": T, "h": np.zeros(n, np.float32)}
    for frame in (0, 2, 4):
        write_npz(run / "particles" / f"{frame:05d}.npz", arrays, frame / 30, frame)
    return run, arrays


def test_bin_slice_gives_the_temperatures_of_the_plane(tmp_path):
    from icemelt.io.slices import bin_slice
    from icemelt.core.state import KIND_BY_NAME

    _, a = _slice_run(tmp_path)
    s = bin_slice(a["x"], a["kind"], a["T"], axis=1, at=0.15, spacing=0.1,
                  lo=(0, 0, 0), hi=(1.0, 0.4, 1.0))
    assert s.temperature.shape == (10, 10) and s.axes == (0, 2)
    np.testing.assert_allclose(s.u_edges, np.linspace(0, 1, 11), atol=1e-12)
    air = ~np.isnan(s.temperature)
    assert np.all(s.kind[air] == KIND_BY_NAME["air"])
    left, right = s.temperature[1:, :5], s.temperature[1:, 5:]
    assert np.nanmax(np.abs(left - 10.0)) == 0.0 and np.nanmax(np.abs(right - 40.0)) == 0.0
    assert np.all(s.kind[3:5, 3:5] == KIND_BY_NAME["ice"]) and np.isnan(s.temperature[3:5, 3:5]).all()
    assert np.all(s.kind[0] == KIND_BY_NAME["solid"])
    assert air.sum() == 100 - 4 - 10
    # the layer at y = 0.35 (7 degC warmer) is within 0.75 spacing of 0.3, not of 0.15
    s2 = bin_slice(a["x"], a["kind"], a["T"], axis=1, at=0.3, spacing=0.1,
                   lo=(0, 0, 0), hi=(1.0, 0.4, 1.0))
    assert s2.temperature[8, 0] == pytest.approx((10.0 + 17.0) / 2)


def test_slice_picture_colours_map_back_to_temperatures(tmp_path):
    """Pixels at the centre of cells left and right of x = 0.5 read back, through the
    colour map, as 10 and 40 degC; the ice cell shows the ice colour."""
    from matplotlib import colormaps

    from icemelt.io.plots import _save
    from icemelt.io.slices import COLORMAP, KIND_RGB, bin_slice, slice_figure, temperature_norm

    _, a = _slice_run(tmp_path)
    s = bin_slice(a["x"], a["kind"], a["T"], axis=1, at=0.15, spacing=0.1,
                  lo=(0, 0, 0), hi=(1.0, 0.4, 1.0))
    fig, ax = slice_figure(s, vmin=0.0, vmax=50.0, title="test")
    path = _save(fig, tmp_path / "slice.png")
    img = iio.imread(path)[..., :3].astype(float) / 255.0
    lut = colormaps[COLORMAP](np.linspace(0, 1, 256))[:, :3]

    def pixel(u, v):
        px, py = ax.transData.transform((u, v))
        return img[int(round(img.shape[0] - py)), int(round(px))]

    def temperature(rgb):
        i = np.argmin(np.sum((lut - rgb) ** 2, axis=1))
        return 50.0 * i / 255

    for u, v, want in ((0.15, 0.75, 10.0), (0.25, 0.25, 10.0), (0.85, 0.75, 40.0), (0.65, 0.45, 40.0)):
        assert temperature(pixel(u, v)) == pytest.approx(want, abs=0.5), (u, v)
    # with the scale centred on the room (20 degC): 10 degC at 0.25, 40 degC at 0.5 + 0.5 * 20/30
    norm = temperature_norm(0.0, 50.0, 20.0)
    assert float(norm(10.0)) == pytest.approx(0.25) and float(norm(40.0)) == pytest.approx(5 / 6)
    fig, ax = slice_figure(s, vmin=0.0, vmax=50.0, title="test", vcenter=20.0)
    img = iio.imread(_save(fig, tmp_path / "slice2.png"))[..., :3].astype(float) / 255.0
    for u, v, want in ((0.15, 0.75, 0.25), (0.85, 0.75, 5 / 6)):
        i = np.argmin(np.sum((lut - pixel(u, v)) ** 2, axis=1))
        assert i / 255 == pytest.approx(want, abs=0.01), (u, v)
    np.testing.assert_allclose(pixel(0.4, 0.4), KIND_RGB["ice"], atol=2 / 255)
    np.testing.assert_allclose(pixel(0.55, 0.05), KIND_RGB["solid"], atol=2 / 255)


def test_plot_command_draws_air_slices(tmp_path, capsys):
    run, _ = _slice_run(tmp_path)
    (run / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _records()))
    assert cli.main(["plot", str(run), "--slice-frames", "0,3", "--slice-axis", "y"]) == 0
    out = capsys.readouterr().out
    assert "7 plots" in out and "air_slice_00000.png" in out
    # frame 3 has no file: the nearest, 2 (ties go to the earlier), is drawn
    assert sorted(p.name for p in (run / "plots").glob("air_slice_*")) == [
        "air_slice_00000.png", "air_slice_00002.png"]
    img = iio.imread(run / "plots" / "air_slice_00002.png")
    assert img.shape[:2] == (SIZE_PX[1], SIZE_PX[0])


def test_default_slices_spread_over_the_run_through_the_ice(tmp_path):
    from icemelt.io.slices import choose_frames, plot_air_slices

    assert choose_frames(list(range(0, 181, 2)), None) == [0, 60, 120, 180]
    assert choose_frames([0, 2], None) == [0, 2]
    run, _ = _slice_run(tmp_path)
    files = plot_air_slices(run)
    assert [p.name for p in files] == ["air_slice_00000.png", "air_slice_00002.png",
                                       "air_slice_00004.png"]
    with pytest.raises(ValueError):
        plot_air_slices(run, axis="q")


def test_bad_slice_options_exit_2(tmp_path, capsys):
    run, _ = _slice_run(tmp_path)
    (run / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _records()))
    for argv in (["--slice-frames", "a,b"], ["--slice-axis", "w"], ["--slice-at", "nan"]):
        assert cli.main(["plot", str(run)] + argv) == 2
        _one_error_line(capsys)
