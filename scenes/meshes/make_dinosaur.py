"""Build scenes/meshes/dinosaur.obj: an ice dinosaur from trimesh primitives.

    python scenes/meshes/make_dinosaur.py

The shapes overlap (a union of closed shells); icemelt's voxelizer takes the union,
so no boolean operation is needed. Units are metres, z up, the dinosaur faces +x,
its feet stand on z = 0. About 0.72 m long and 0.42 m tall: a thick body and tail,
two legs set back under the hips, a neck and head, and two thin arms reaching forward
and down (PARTS). The centre of mass lies about 2.5 cm ahead of the toes, so the dinosaur
leans on its arms (they rest on the front support in scenes/dinosaur.yaml) and tips
forward once they have melted.
"""
from pathlib import Path

import numpy as np
import trimesh


def _ellipsoid(center, radii, subdivisions=3):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.apply_scale(radii)
    m.apply_translation(center)
    return m


def _limb(a, b, radius, sections=24):
    """A capsule from point a to point b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    m = trimesh.creation.capsule(height=length, radius=radius, count=[sections, sections])
    # the axis of the capsule runs along z; put it at 0 .. length (trimesh versions
    # differ: older ones start the axis at 0, newer ones centre the capsule)
    m.apply_translation([0.0, 0.0, -m.bounds[0][2] - radius])
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis / length))
    m.apply_translation(a)
    return m


#: The parts: (name, shape, parameters), metres, before the shift that stands the feet
#: on z = 0 (the feet already reach z = 0, so there is none). "ellipsoid": centre,
#: radii; "limb": a capsule from a to b with a radius. The limbs are at least four
#: scenes/dinosaur.yaml spacings across; the arms are the thinnest, the left one thinner
#: than the right so that they do not go at the same moment.
PARTS = [
    ("body", "ellipsoid", ([0.0, 0.0, 0.22], [0.17, 0.085, 0.095])),
    ("neck", "limb", ([0.12, 0.0, 0.25], [0.21, 0.0, 0.36], 0.045)),
    ("head", "ellipsoid", ([0.25, 0.0, 0.375], [0.065, 0.045, 0.045])),
    ("tail", "limb", ([-0.14, 0.0, 0.22], [-0.26, 0.0, 0.17], 0.055)),         # thick
    ("tail_end", "limb", ([-0.26, 0.0, 0.17], [-0.36, 0.0, 0.10], 0.036)),     # thin
    ("left_leg", "limb", ([-0.04, 0.055, 0.18], [-0.10, 0.06, 0.04], 0.04)),
    ("right_leg", "limb", ([-0.04, -0.055, 0.18], [-0.10, -0.06, 0.04], 0.04)),
    ("left_foot", "ellipsoid", ([-0.09, 0.062, 0.02], [0.055, 0.035, 0.02])),
    ("right_foot", "ellipsoid", ([-0.09, -0.062, 0.02], [0.055, 0.035, 0.02])),
    ("left_arm", "limb", ([0.11, 0.05, 0.20], [0.21, 0.05, 0.106], 0.026)),
    ("right_arm", "limb", ([0.11, -0.05, 0.20], [0.21, -0.05, 0.109], 0.029)),
]
#: The thin parts of the paper's Fig. 3 text, which melt first.
THIN_PARTS = ("left_arm", "right_arm", "left_leg", "right_leg", "tail_end")


def dinosaur() -> trimesh.Trimesh:
    parts = [_ellipsoid(*p) if shape == "ellipsoid" else _limb(*p) for _, shape, p in PARTS]
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0][2]])  # stand on z = 0
    return mesh


def _segment_distance(x, a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip((x - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[:, None] * ab), axis=1)


def part_depth(x, name) -> np.ndarray:
    """How deep (m, negative outside) the points ``x`` (N, 3), in mesh coordinates, lie
    inside the part ``name`` of PARTS; for an ellipsoid scaled by its smallest radius."""
    shape, p = {n: (s, q) for n, s, q in PARTS}[name][0:2]
    x = np.asarray(x, float).reshape(-1, 3)
    if shape == "limb":
        return p[2] - _segment_distance(x, p[0], p[1])
    c, r = np.asarray(p[0], float), np.asarray(p[1], float)
    return min(r) * (1.0 - np.linalg.norm((x - c) / r, axis=1))


def part_of(x) -> np.ndarray:
    """Index into PARTS of the part each point of ``x`` (N, 3, mesh coordinates) lies
    deepest in: the layout the tests use to tell thin parts from the torso."""
    return np.argmax(np.stack([part_depth(x, n) for n, _, _ in PARTS]), axis=0)


def main() -> None:
    out = Path(__file__).resolve().parent / "dinosaur.obj"
    mesh = dinosaur()
    mesh.export(out)
    lo, hi = mesh.bounds
    print(f"wrote {out}: {len(mesh.faces)} triangles, {len(parts_of(mesh))} shells, "
          f"bounds {np.round(lo, 3)} .. {np.round(hi, 3)} m")


def parts_of(mesh):
    return mesh.split(only_watertight=False)


if __name__ == "__main__":
    main()
