"""Build scenes/meshes/dinosaur.obj: an ice dinosaur from trimesh primitives.

    python scenes/meshes/make_dinosaur.py

The shapes overlap (a union of closed shells); icemelt's voxelizer takes the union,
so no boolean operation is needed. Units are metres, z up, the dinosaur faces +x,
its feet stand on z = 0. About 0.71 m long and 0.42 m tall: a thick body and tail,
two legs set back under the hips, a neck and head, and two thin arms reaching forward
and down. The centre of mass lies about 2.5 cm ahead of the toes, so the dinosaur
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


def dinosaur() -> trimesh.Trimesh:
    parts = [
        _ellipsoid([0.0, 0.0, 0.22], [0.17, 0.085, 0.095]),               # body
        _limb([0.12, 0.0, 0.25], [0.21, 0.0, 0.36], 0.045),              # neck
        _ellipsoid([0.25, 0.0, 0.375], [0.065, 0.04, 0.04]),              # head
        _limb([-0.14, 0.0, 0.22], [-0.26, 0.0, 0.17], 0.055),            # tail, thick
        _limb([-0.26, 0.0, 0.17], [-0.36, 0.0, 0.10], 0.032),            # tail, thin end
        _limb([-0.04, 0.055, 0.18], [-0.10, 0.06, 0.035], 0.035),        # left leg
        _limb([-0.04, -0.055, 0.18], [-0.10, -0.06, 0.035], 0.035),      # right leg
        _ellipsoid([-0.09, 0.062, 0.02], [0.05, 0.03, 0.02]),              # left foot
        _ellipsoid([-0.09, -0.062, 0.02], [0.05, 0.03, 0.02]),             # right foot
        _limb([0.11, 0.05, 0.20], [0.21, 0.05, 0.10], 0.018),            # left arm (thin)
        _limb([0.11, -0.05, 0.20], [0.21, -0.05, 0.10], 0.022),          # right arm (thin)
    ]
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0][2]])  # stand on z = 0
    return mesh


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
