"""Frames of a run rendered as Ray tasks on a local two-worker Ray instance: the
pictures come back into the run folder and equal the serial render's, pixel for pixel."""
import numpy as np
import pytest

from icemelt.app import cli

ray = pytest.importorskip("ray")

SCENE = """\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.3, 0.2, 0.3]}
spacing: 0.03
time: {frames: 2, fps: 30}
objects:
  - {kind: ice, primitive: {type: box, size: [0.09, 0.09, 0.09]}, position: [0.2, 0.1, 0.1]}
  - {kind: solid, primitive: {type: box, size: [0.06, 0.06, 0.06]}, position: [0.06, 0.1, 0.03]}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.12, 0.2, 0.15]}
render: {resolution: [32, 24], spp: 4}
"""


def test_ray_frames_equal_serial_frames(tmp_path, capsys):
    import imageio.v3 as iio

    scene = tmp_path / "tiny.yaml"
    scene.write_text(SCENE)
    out = tmp_path / "out"
    assert cli.main(["run", str(scene), "--out", str(out), "--render", "none", "-q"]) == 0
    run = out / "tiny"
    assert cli.main(["render", str(run), "--arch", "cpu"]) == 0
    serial = {p.name: iio.imread(p) for p in sorted((run / "frames").iterdir())}
    assert sorted(serial) == ["00000.png", "00001.png", "00002.png"]
    for p in (run / "frames").iterdir():
        p.unlink()
    (run / "video.mp4").unlink()
    capsys.readouterr()

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(cli.default_scene().parents[1])}})
    try:
        assert cli.main(["render", str(run), "--arch", "cpu", "--cluster", "ray"]) == 0
        assert ray.is_initialized()  # an existing connection is used and left open
    finally:
        ray.shutdown()
    assert "rendered 3 frames (path)" in capsys.readouterr().out
    assert (run / "video.mp4").stat().st_size > 0
    for name, px in serial.items():
        got = iio.imread(run / "frames" / name)
        assert got.shape == (24, 32, 3)
        np.testing.assert_array_equal(got, px)
    assert np.ptp(serial["00000.png"]) > 30  # a real picture, not a flat one


def test_cluster_address_is_checked(tmp_path, capsys):
    from icemelt.render.cluster import parse_cluster

    assert parse_cluster("ray") is None
    assert parse_cluster("ray://head:10001") == "ray://head:10001"
    (tmp_path / "run" / "particles").mkdir(parents=True)
    (tmp_path / "run" / "scene.yaml").write_text(SCENE)
    np.savez(tmp_path / "run" / "particles" / "00000.npz", x=np.zeros((1, 3), np.float32),
             kind=np.zeros(1, np.int32), obj=np.zeros(1, np.int32))
    assert cli.main(["render", str(tmp_path / "run"), "--cluster", "slurm"]) == 2
    assert "--cluster 'slurm'" in capsys.readouterr().err
