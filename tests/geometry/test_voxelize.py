"""Voxelization, mesh loading and primitives: counts and volumes against exact values."""
import math

import numpy as np
import pytest
import trimesh

from icemelt.geometry.meshio import MeshError, load_mesh, prepare_mesh
from icemelt.geometry.primitives import (analytic_volume, primitive_mesh, rotation_matrix,
                                         transform_mesh)
from icemelt.geometry.voxelize import lattice_points, voxelize
from icemelt.scene import schema

H = 0.01  # lattice spacing (m)


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation((lo + hi) / 2)
    return box


def _volume(idx: np.ndarray, spacing: float = H) -> float:
    return len(idx) * spacing**3


def _as_set(idx: np.ndarray) -> set:
    return set(map(tuple, idx.tolist()))


def _winding_brute_force(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (sum of signed solid angles / 4 pi), van Oosterom &
    Strackee 1983 formula, for every point against every triangle: (P,) float64."""
    tri = mesh.triangles[None, :, :, :] - points[:, None, None, :]  # (P, T, 3, 3)
    a, b, c = tri[:, :, 0], tri[:, :, 1], tri[:, :, 2]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    det = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ptk,ptk->pt", a, b) * lc
           + np.einsum("ptk,ptk->pt", b, c) * la + np.einsum("ptk,ptk->pt", c, a) * lb)
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * math.pi)


# --------------------------------------------------------------------- volumes

def test_sphere_volume_within_2_percent():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)  # 20 spacings across
    idx = voxelize(sphere, H, (0.0, 0.0, 0.0))
    err = _volume(idx) / (4.0 / 3.0 * math.pi * 0.1**3) - 1.0
    assert abs(err) < 0.02, f"sphere volume error {err:+.4f}"
    assert idx.dtype == np.int32 and idx.shape[1] == 3


def test_torus_volume_within_2_percent():
    major, minor = 0.2, 0.1  # tube 20 spacings across
    torus = trimesh.creation.torus(major, minor, major_sections=128, minor_sections=64)
    idx = voxelize(torus, H, (0.001, -0.002, 0.0))
    err = _volume(idx) / (2.0 * math.pi**2 * major * minor**2) - 1.0
    assert abs(err) < 0.02, f"torus volume error {err:+.4f}"
    # the hole is empty: no lattice point within major - minor of the axis
    r_xy = np.linalg.norm(lattice_points(idx, H, (0.001, -0.002, 0.0))[:, :2], axis=1)
    assert r_xy.min() > major - minor - 1e-6


def test_aligned_box_gives_exact_count_and_sorted_unique_output():
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))  # faces halfway between lattice planes
    idx = voxelize(box, H, (0.0, 0.0, 0.0))
    assert len(idx) == 20 * 10 * 5
    assert idx.min(axis=0).tolist() == [0, 0, 0] and idx.max(axis=0).tolist() == [19, 9, 4]
    order = np.lexsort((idx[:, 2], idx[:, 1], idx[:, 0]))
    assert (order == np.arange(len(idx))).all()
    assert len(_as_set(idx)) == len(idx)


def test_negative_indices_and_lattice_points():
    box = _box((-0.05, -0.03, -0.02), (0.0, 0.0, 0.0))
    idx = voxelize(box, H, (0.0, 0.0, 0.0))
    assert len(idx) == 5 * 3 * 2
    assert idx.min(axis=0).tolist() == [-5, -3, -2] and idx.max(axis=0).tolist() == [-1, -1, -1]
    pts = lattice_points(idx, H, (0.0, 0.0, 0.0))
    assert pts.dtype == np.float32
    np.testing.assert_allclose(pts[0], [-0.045, -0.025, -0.015], atol=1e-7)


@pytest.mark.parametrize("subdivisions", [0, 2])
def test_columns_through_edges_and_vertices_counted_once(subdivisions):
    # spacing 1, lattice points at integers: every vertex and edge of the box lies on
    # lattice columns; the (eps, eps^2) tie-break puts column x=0 in and x=4 out.
    box = _box((0.0, 0.0, 0.3), (4.0, 4.0, 2.3))
    for _ in range(subdivisions):
        box = box.subdivide()
    idx = voxelize(box, 1.0, (-0.5, -0.5, -0.5))
    assert len(idx) == 4 * 4 * 2
    assert idx[:, :2].min() == 0 and idx[:, :2].max() == 3


# --------------------------------------------------------------------- transforms

def _points_in_rotated_rect(angle_deg, centre, half) -> int:
    """Lattice columns (spacing H, origin 0) inside a rectangle rotated about z: exact count."""
    g = (np.arange(100) + 0.5) * H
    x, y = np.meshgrid(g - centre[0], g - centre[1], indexing="ij")
    a = math.radians(angle_deg)
    u, v = x * math.cos(a) + y * math.sin(a), -x * math.sin(a) + y * math.cos(a)
    return int(np.count_nonzero((np.abs(u) < half[0]) & (np.abs(v) < half[1])))


def test_rotated_box_keeps_volume():
    box = _box((-0.1, -0.05, -0.025), (0.1, 0.05, 0.025))
    for angle in (17.0, 30.0, 45.0):
        # z faces at 0.08 and 0.13 m, between lattice planes: exactly 5 layers
        rotated = transform_mesh(box, 1.0, (0.0, 0.0, angle), (0.3, 0.2, 0.105))
        n = len(voxelize(rotated, H))
        assert n == 5 * _points_in_rotated_rect(angle, (0.3, 0.2), (0.1, 0.05))
        # at 45 deg whole diagonal rows of the lattice enter together (+9%, exact above)
        if angle != 45.0:
            assert abs(n * H**3 / 1e-3 - 1.0) < 0.02, f"rotated {angle} deg: {n} points"
    tilted = transform_mesh(box, 1.0, (20.0, 35.0, 50.0), (0.0, 0.0, 0.0))
    err = _volume(voxelize(tilted, H)) / 1e-3 - 1.0
    assert abs(err) < 0.02, f"tilted box volume error {err:+.4f}"


def test_scale_doubles_count():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    n1 = len(voxelize(sphere, H, (0.0013, 0.0021, 0.0034)))
    n2 = len(voxelize(transform_mesh(sphere, (2.0, 1.0, 1.0)), H, (0.0013, 0.0021, 0.0034)))
    assert abs(n2 / n1 - 2.0) < 0.04, f"count ratio {n2 / n1:.4f}"


def test_transform_order_scale_rotate_translate():
    # R = Rz @ Ry @ Rx: x-axis rotated 90 deg about y lands on -z, then z by 90 keeps it
    r = rotation_matrix((0.0, 90.0, 90.0))
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(r @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    box = _box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    moved = transform_mesh(box, (2.0, 1.0, 1.0), (0.0, 0.0, 90.0), (1.0, 2.0, 3.0))
    np.testing.assert_allclose(moved.bounds, [[0.5, 1.0, 2.5], [1.5, 3.0, 3.5]], atol=1e-12)
    np.testing.assert_allclose(box.bounds, [[-0.5] * 3, [0.5] * 3])  # input untouched


# --------------------------------------------------------------------- overlapping shells

def test_overlapping_spheres_give_the_union():
    r, d = 0.1, 0.1
    a = trimesh.creation.icosphere(subdivisions=4, radius=r)
    b = a.copy()
    b.apply_translation((d, 0.0, 0.0))
    both = trimesh.util.concatenate([a, b])  # two shells, not booleaned
    origin = (0.0017, 0.0029, -0.0031)
    idx = voxelize(both, H, origin)
    union = _as_set(voxelize(a, H, origin)) | _as_set(voxelize(b, H, origin))
    assert _as_set(idx) == union and len(idx) == len(union)
    lens = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12.0
    exact = 2 * 4.0 / 3.0 * math.pi * r**3 - lens
    err = _volume(idx) / exact - 1.0
    assert abs(err) < 0.02, f"union volume error {err:+.4f}"


def test_inner_shell_facing_inward_is_a_cavity():
    outer = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    inner = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    inner.invert()
    idx = voxelize(trimesh.util.concatenate([outer, inner]), H, (0.0011, 0.0023, 0.0037))
    exact = 4.0 / 3.0 * math.pi * (0.1**3 - 0.05**3)
    assert abs(_volume(idx) / exact - 1.0) < 0.02
    assert np.linalg.norm(lattice_points(idx, H, (0.0011, 0.0023, 0.0037)), axis=1).min() > 0.045


# --------------------------------------------------------------------- brute force

def test_matches_brute_force_winding_number():
    mesh = trimesh.creation.torus(0.06, 0.025, major_sections=24, minor_sections=12)
    mesh = transform_mesh(mesh, (1.0, 0.8, 1.3), (23.0, -41.0, 12.0), (0.013, -0.007, 0.021))
    origin = np.array([0.00123, 0.00457, -0.00289])
    idx = voxelize(mesh, H, origin)
    lo = np.floor((mesh.bounds[0] - origin) / H - 0.5).astype(int)
    hi = np.ceil((mesh.bounds[1] - origin) / H - 0.5).astype(int)
    grid = np.stack(np.meshgrid(*[np.arange(l, h + 1) for l, h in zip(lo, hi)], indexing="ij"),
                    axis=-1).reshape(-1, 3)
    winding = _winding_brute_force(mesh, origin + H * (grid + 0.5))
    # no lattice point lies on the surface: every winding number is an integer
    assert np.abs(winding - np.round(winding)).max() < 1e-6
    inside = grid[np.round(winding) >= 1]
    assert len(inside) > 500
    assert _as_set(idx) == _as_set(inside)


# --------------------------------------------------------------------- open meshes

def test_box_missing_one_triangle_is_repaired():
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))
    holed = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    assert not holed.is_watertight
    assert len(voxelize(holed, H)) == 1000


def test_box_missing_one_face_is_repaired():
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))
    top = np.flatnonzero(box.face_normals[:, 2] > 0.5)
    holed = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    assert len(voxelize(holed, H)) == 1000


def _faces_touching_vertex(box: trimesh.Trimesh, v: int) -> np.ndarray:
    return np.flatnonzero((box.faces == v).any(axis=1))


@pytest.mark.parametrize("hole", ["two_faces", "vertex_umbrella"])
def test_unrepairable_open_box_raises(hole):
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))
    if hole == "two_faces":  # top and +x faces: one 6-edge hole
        drop = np.flatnonzero((box.face_normals[:, 2] > 0.5) | (box.face_normals[:, 0] > 0.5))
    else:  # all triangles at one corner: a non-planar 4-edge hole
        drop = _faces_touching_vertex(box, 0)
    holed = trimesh.Trimesh(box.vertices, np.delete(box.faces, drop, axis=0), process=False)
    holed.metadata["source"] = "holed_box.stl"
    with pytest.raises(MeshError) as err:
        voxelize(holed, H)
    msg = str(err.value)
    assert "holed_box.stl" in msg and "not watertight" in msg and "\n" not in msg


def test_flat_meshes_raise():
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(MeshError, match=r"not watertight \(3 open"):
        prepare_mesh(sheet)
    closed_flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 1]],
                                  process=False)
    with pytest.raises(MeshError, match="no volume"):
        prepare_mesh(closed_flat)
    with pytest.raises(MeshError, match="no faces"):
        prepare_mesh(trimesh.Trimesh())


def test_inside_out_mesh_is_inverted():
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))
    box.invert()
    assert len(voxelize(box, H)) == 1000


# --------------------------------------------------------------------- loading

def test_load_mesh_round_trips_and_flattens_scenes(tmp_path):
    box = _box((0.0, 0.0, 0.0), (0.2, 0.1, 0.05))
    for ext in ("obj", "stl", "ply", "off"):
        path = tmp_path / f"box.{ext}"
        box.export(path)
        mesh = load_mesh(path)
        assert mesh.metadata["source"] == str(path)
        assert abs(mesh.volume / 1e-3 - 1.0) < 1e-6  # stl stores float32
        assert len(voxelize(mesh, H)) == 1000
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="a")
    scene.add_geometry(box, node_name="b",
                       transform=trimesh.transformations.translation_matrix((0.5, 0, 0)))
    scene.export(tmp_path / "two.glb")
    two = load_mesh(tmp_path / "two.glb")
    assert len(two.faces) == 24 and abs(two.volume - 2e-3) < 1e-9
    assert len(voxelize(two, H)) == 2000


def test_load_mesh_errors(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_mesh(tmp_path / "missing.obj")
    with pytest.raises(MeshError, match="directory"):
        load_mesh(tmp_path)
    (tmp_path / "shape.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(tmp_path / "shape.xyz")
    rng = np.random.default_rng(0)
    for name in ("garbage.obj", "garbage.stl", "garbage.ply", "empty.obj"):
        data = b"" if name.startswith("empty") else rng.integers(0, 256, 4099, dtype=np.uint8).tobytes()
        (tmp_path / name).write_bytes(data)
        with pytest.raises(MeshError) as err:
            load_mesh(tmp_path / name)
        assert name in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------- primitives

@pytest.mark.parametrize("prim", [
    schema.Box(type="box", size=(0.2, 0.1, 0.05)),
    schema.Sphere(type="sphere", radius=0.1),
    schema.Cylinder(type="cylinder", radius=0.05, height=0.2),
    schema.Capsule(type="capsule", radius=0.05, height=0.1),
])
def test_primitive_meshes(prim):
    mesh = primitive_mesh(prim)
    exact = analytic_volume(prim)
    assert mesh.is_watertight
    assert abs(mesh.volume / exact - 1.0) < 0.005
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    if isinstance(prim, schema.Capsule):
        assert abs(mesh.extents[2] - (prim.height + 2 * prim.radius)) < 1e-12
    err = _volume(voxelize(mesh, H, (0.0011, 0.0007, 0.0013))) / exact - 1.0
    assert abs(err) < 0.02, f"{prim.type} voxel volume error {err:+.4f}"
