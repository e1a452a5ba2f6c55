"""Particle sets to meshes: Zhu-Bridson field, marching cubes, mesh files."""
import math

import numpy as np
import pytest
import trimesh

from icemelt.io.meshes import mesh_path, write_mesh
from icemelt.core.state import KIND_ICE, KIND_SOLID, KIND_WATER
from icemelt.surface import extract_surface, surfaces_by_kind
from icemelt.surface.field import SUPPORT, particle_field
from icemelt.surface.marching_cubes import marching_cubes
from icemelt.surface.tables import EDGES, tables

DX = 0.02                                    # particle spacing (m)
CENTRE = np.array([0.311, 0.173, 0.527])    # not on the lattice or the grid
RADIUS = 10.0 * DX                           # sphere of 10 spacings (m)


def _lattice(lo_count, hi_count):
    """Lattice points CENTRE + DX * (i, j, k) for i, j, k in [lo_count, hi_count)."""
    g = np.arange(lo_count, hi_count, dtype=np.float64) * DX
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return p + CENTRE


@pytest.fixture(scope="module")
def sphere_particles():
    p = _lattice(-11, 12)
    return p[np.linalg.norm(p - CENTRE, axis=1) < RADIUS].astype(np.float32)


@pytest.fixture(scope="module")
def sphere_field(sphere_particles):
    return particle_field(sphere_particles, DX)


@pytest.fixture(scope="module")
def sphere_mesh(sphere_field):
    f = sphere_field
    return marching_cubes(f.values, f.origin, f.cell, f.iso)


def test_sphere_is_watertight_with_the_right_volume_and_area(sphere_particles, sphere_mesh):
    mesh = sphere_mesh
    volume = 4.0 / 3.0 * math.pi * RADIUS**3
    area = 4.0 * math.pi * RADIUS**2
    assert len(sphere_particles) * DX**3 == pytest.approx(volume, rel=0.01)
    assert mesh.is_watertight
    assert mesh.euler_number == 2  # one closed genus-0 surface
    # Measured: volume -0.1 %, area +2.7 % (the lattice's steps on the sphere add area).
    assert abs(mesh.volume / volume - 1.0) < 0.03
    assert abs(mesh.area / area - 1.0) < 0.05


def test_grid_covers_the_particles_not_more(sphere_particles, sphere_field):
    f = sphere_field
    assert f.cell == pytest.approx(DX / 2)
    margin = SUPPORT * DX + 1.5 * f.cell
    np.testing.assert_allclose(f.origin, sphere_particles.min(axis=0) - margin, atol=1e-6)
    extent = np.array(f.values.shape) - 1
    span = sphere_particles.max(axis=0) - sphere_particles.min(axis=0) + 2 * margin
    assert np.all(extent * f.cell >= span - 1e-6)
    assert np.all(extent * f.cell < span + f.cell + 1e-6)
    # The border is outside, so the surface closes inside the grid.
    for axis in range(3):
        assert f.values.take([0, -1], axis=axis).min() > 0.0
    assert f.values.min() < -0.3 * DX


def test_winding_and_normals_point_outwards(sphere_mesh):
    mesh = sphere_mesh
    assert mesh.volume > 0.0
    out = mesh.vertices - CENTRE
    assert np.all(np.einsum("ij,ij->i", mesh.vertex_normals, out) > 0.0)
    np.testing.assert_allclose(np.linalg.norm(mesh.vertex_normals, axis=1), 1.0, atol=1e-5)
    # Right-hand winding agrees with the field gradient normals.
    centroids = mesh.triangles_center - CENTRE
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals, centroids) > 0.0)
    cos = np.einsum("ij,ij->i", mesh.face_normals, mesh.vertex_normals[mesh.faces].mean(axis=1))
    assert np.median(cos) > 0.98


def test_vertices_match_skimage(sphere_field, sphere_mesh):
    skimage_measure = pytest.importorskip("skimage.measure")
    from scipy.spatial import cKDTree

    f = sphere_field
    idx, _, _, _ = skimage_measure.marching_cubes(f.values, level=f.iso)
    theirs = f.origin + f.cell * idx.astype(np.float64)
    ours = sphere_mesh.vertices
    d_ours = cKDTree(theirs).query(ours)[0].max()
    d_theirs = cKDTree(ours).query(theirs)[0].max()
    assert max(d_ours, d_theirs) < 1e-4 * f.cell


def test_box_of_lattice_particles_has_flat_faces():
    p = _lattice(0, 10).astype(np.float32)
    mesh = extract_surface(p, DX)
    assert mesh.is_watertight
    top = p[:, 2].max() + 0.5 * DX
    v = mesh.vertices
    inner = (v[:, 2] > top - 0.3 * DX) & np.all(
        (v[:, :2] > p[:, :2].min(axis=0) + 1.5 * DX) & (v[:, :2] < p[:, :2].max(axis=0) - 1.5 * DX), axis=1)
    assert inner.sum() > 100
    assert v[inner, 2].std() < 0.05 * DX
    # Half a spacing above the last layer, less marching cubes' interpolation error.
    assert abs(v[inner, 2].mean() - top) < 0.02 * DX
    faces = np.all(inner[mesh.faces], axis=1)
    assert faces.sum() > 100
    tilt = np.degrees(np.arccos(np.clip(mesh.face_normals[faces, 2], -1.0, 1.0)))
    assert tilt.max() < 2.0
    tilt_v = np.degrees(np.arccos(np.clip(mesh.vertex_normals[inner, 2], -1.0, 1.0)))
    assert tilt_v.max() < 2.0


def test_random_field_gives_closed_mesh_matching_skimage():
    # Many ambiguous faces: the tables must still close every surface.
    rng = np.random.default_rng(7)
    values = np.ones((18, 17, 16), dtype=np.float32)
    values[1:-1, 1:-1, 1:-1] = rng.uniform(-1.0, 1.0, size=(16, 15, 14))
    mesh = marching_cubes(values, (1.0, 2.0, 3.0), 0.1, 0.0)
    assert len(mesh.faces) > 1000
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.0
    crossing = sum(int(((np.diff(values < 0.0, axis=a)) != 0).sum()) for a in range(3))
    assert len(mesh.vertices) == crossing  # one vertex per crossing grid edge
    skimage_measure = pytest.importorskip("skimage.measure")
    # Lorensen mode: Lewiner's mode adds points inside some ambiguous cells.
    idx, _, _, _ = skimage_measure.marching_cubes(values, level=0.0, method="lorensen")
    ours = np.unique(np.round((mesh.vertices - (1.0, 2.0, 3.0)) / 0.1, 5), axis=0)
    theirs = np.unique(np.round(idx.astype(np.float64), 5), axis=0)
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(ours, theirs, atol=1e-4)


def test_tables_use_exactly_the_crossed_edges():
    edge_table, tri_table = tables()
    for case in range(256):
        crossed = {e for e, (a, b) in enumerate(EDGES) if (case >> a & 1) != (case >> b & 1)}
        used = set(tri_table[case][tri_table[case] >= 0].tolist())
        assert used == crossed
        assert edge_table[case] == sum(1 << e for e in crossed)
    assert (tri_table[:, -1] == -1).all()
    assert tri_table[0, 0] == -1 and tri_table[255, 0] == -1


def _compiled_counts():
    import icemelt.surface.field as field_module
    import icemelt.surface.marching_cubes as mc_module

    kernels = (field_module._field, mc_module._count, mc_module._vertices, mc_module._triangles)
    counts = [getattr(k._primal, "compiled_kernels", None) for k in kernels]
    if any(c is None for c in counts):
        pytest.skip("this Taichi version does not expose compiled kernels")
    return [len(c) for c in counts]


def test_kernels_compile_once_for_any_grid_size():
    sizes = (1, 40, 300)
    counts = []
    for n in sizes:
        x = np.random.default_rng(n).uniform(0.0, 0.1 * n ** (1 / 3), (n, 3)).astype(np.float32)
        assert extract_surface(x, DX).is_watertight
        counts.append(_compiled_counts())
    assert counts[0] == counts[-1]  # grid sizes differ, kernels are reused


def test_device_arrays_give_the_same_mesh(monkeypatch):
    # On GPU backends the kernels get ti.ndarray copies instead of numpy arrays.
    import icemelt.surface.marching_cubes as mc_module

    x = np.random.default_rng(3).uniform(0.0, 0.2, (300, 3)).astype(np.float32)
    host = extract_surface(x, DX)
    monkeypatch.setattr(mc_module, "_on_host", lambda: False)
    device = extract_surface(x, DX)
    assert len(host.faces) > 100
    np.testing.assert_array_equal(device.faces, host.faces)
    np.testing.assert_array_equal(device.vertices, host.vertices)
    np.testing.assert_array_equal(device.vertex_normals, host.vertex_normals)


def test_empty_input_gives_empty_mesh():
    mesh = extract_surface(np.zeros((0, 3), dtype=np.float32), DX)
    assert len(mesh.vertices) == 0 and len(mesh.faces) == 0
    nothing = marching_cubes(np.ones((4, 4, 4), dtype=np.float32), (0, 0, 0), 1.0, 0.0)
    assert len(nothing.faces) == 0


def test_single_particle_gives_small_closed_mesh():
    x = np.array([[0.1234, 0.5678, 0.9012]], dtype=np.float32)
    mesh = extract_surface(x, DX)
    assert mesh.is_watertight
    assert mesh.volume > 0.0
    # phi = |x - x_i| - r exactly: vertices (linear crossings of a convex function) lie
    # on or inside the sphere of radius r = 13/24 DX, but not far inside.
    radius = 13.0 / 24.0 * DX
    r = np.linalg.norm(mesh.vertices - x[0], axis=1)
    assert r.max() <= radius * (1 + 1e-4)
    assert r.min() > 0.6 * radius
    assert 0.3 < mesh.volume / (4.0 / 3.0 * math.pi * radius**3) < 1.0


def test_weight_floor_removes_the_blob_between_two_particles():
    x = np.array([[0.013, 0.021, 0.037], [0.063, 0.021, 0.037]], dtype=np.float32)  # 2.5 DX apart
    fine = DX / 4  # fine enough to resolve the blob
    assert len(extract_surface(x, DX, fine).split(only_watertight=False)) == 2
    assert len(extract_surface(x, DX, fine, min_weight=1e-9).split(only_watertight=False)) == 3


def test_surfaces_by_kind_skips_walls_and_other_kinds(sphere_particles):
    block = _lattice(0, 6).astype(np.float32) + np.float32(1.0)
    wall = _lattice(0, 4).astype(np.float32) - np.float32(1.0)
    x = np.concatenate([sphere_particles, block, wall, wall + np.float32(0.5)])
    kind = np.concatenate([np.full(len(sphere_particles), KIND_ICE), np.full(len(block), KIND_WATER),
                           np.full(len(wall), KIND_WATER), np.full(len(wall), KIND_SOLID)])
    obj = np.concatenate([np.zeros(len(sphere_particles)), np.ones(len(block)),
                          np.full(len(wall), -1), np.full(len(wall), 2)]).astype(np.int32)
    meshes = surfaces_by_kind({"x": x, "kind": kind, "obj": obj}, DX)
    assert set(meshes) == {"ice", "water"}
    assert meshes["ice"].is_watertight and meshes["water"].is_watertight
    np.testing.assert_allclose(meshes["water"].bounds,
                               [block.min(axis=0) - 0.5 * DX, block.max(axis=0) + 0.5 * DX], atol=0.02 * DX)
    assert abs(meshes["ice"].volume / (4.0 / 3.0 * math.pi * RADIUS**3) - 1.0) < 0.03
    none = surfaces_by_kind({"x": x[:0], "kind": kind[:0], "obj": obj[:0]}, DX, kinds=("ice",))
    assert len(none["ice"].faces) == 0
    with pytest.raises(ValueError, match="unknown particle kind"):
        surfaces_by_kind({"x": x, "kind": kind, "obj": obj}, DX, kinds=("lava",))


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_write_mesh_round_trips(tmp_path, sphere_mesh, fmt):
    path = mesh_path(tmp_path, "ice", 7, fmt)
    assert path == tmp_path / "meshes" / f"ice_00007.{fmt}"
    assert write_mesh(path, sphere_mesh) == path
    back = trimesh.load(path, process=False)
    assert isinstance(back, trimesh.Trimesh)
    np.testing.assert_array_equal(back.faces, sphere_mesh.faces)
    np.testing.assert_allclose(back.vertices, sphere_mesh.vertices, atol=1e-6)
    np.testing.assert_allclose(back.vertex_normals, sphere_mesh.vertex_normals, atol=1e-5)
    assert back.is_watertight
    assert back.volume == pytest.approx(sphere_mesh.volume, rel=1e-5)
    empty = write_mesh(tmp_path / f"empty.{fmt}", trimesh.Trimesh())
    assert len(trimesh.load(empty, process=False, force="mesh").faces) == 0
    with pytest.raises(ValueError, match="cannot write a mesh"):
        write_mesh(tmp_path / "mesh.stl", sphere_mesh)


def test_surface_scene_keys():
    from pydantic import ValidationError

    from icemelt.scene.surface_schema import Surface

    s = Surface()
    assert (s.grid_spacing, s.radius, s.min_weight, s.kinds, s.format) == (None, None, 0.1, ["ice", "water"], "ply")
    s = Surface(grid_spacing=0.004, radius=0.6, kinds=["water"], format="obj")
    mesh = extract_surface(np.zeros((1, 3), dtype=np.float32), DX, s.grid_spacing,
                           radius=s.radius, min_weight=s.min_weight)
    assert np.linalg.norm(mesh.vertices, axis=1).max() <= 0.6 * DX * (1 + 1e-4)
    for bad in ({"kinds": ["air"]}, {"format": "stl"}, {"radius": 0.0}, {"min_weight": 1.0}, {"colour": 1}):
        with pytest.raises(ValidationError):
            Surface(**bad)
