"""Triangle meshes of the scene schema's primitives, and the scene-object transform.

Primitives are centred at the origin; cylinder and capsule axes are local z.  The
tessellations are fine enough that every mesh volume is within 0.5% of the analytic
volume (faceting always loses volume: sphere -0.22%, cylinder -0.16%, capsule -0.26%).
"""
from __future__ import annotations

import logging
import math

import numpy as np
import trimesh

from icemelt.scene import schema

log = logging.getLogger(__name__)

_SPHERE_SUBDIVISIONS = 4   # icosphere, 5120 faces
_ROUND_SECTIONS = 64       # around the cylinder / capsule axis
_CAPSULE_LATITUDE = 32     # latitude sections over both caps


def analytic_volume(prim) -> float:
    """Exact volume (m^3) of a schema primitive, before scaling."""
    if isinstance(prim, schema.Box):
        return float(np.prod(prim.size))
    if isinstance(prim, schema.Sphere):
        return 4.0 / 3.0 * math.pi * prim.radius**3
    if isinstance(prim, schema.Cylinder):
        return math.pi * prim.radius**2 * prim.height
    if isinstance(prim, schema.Capsule):
        return math.pi * prim.radius**2 * prim.height + 4.0 / 3.0 * math.pi * prim.radius**3
    raise TypeError(f"not a primitive: {type(prim).__name__}")


def _centred(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def primitive_mesh(prim) -> trimesh.Trimesh:
    """Closed triangle mesh of a schema Box/Sphere/Cylinder/Capsule, centred at the origin.

    Box: edge lengths ``size`` (m).  Sphere: ``radius`` (m).  Cylinder: ``radius``,
    ``height`` along z (m).  Capsule: ``radius``; ``height`` of the cylindrical part
    along z, total length ``height + 2 * radius`` (m).
    """
    if isinstance(prim, schema.Box):
        mesh = trimesh.creation.box(extents=prim.size)
    elif isinstance(prim, schema.Sphere):
        mesh = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIVISIONS, radius=prim.radius)
    elif isinstance(prim, schema.Cylinder):
        mesh = trimesh.creation.cylinder(radius=prim.radius, height=prim.height,
                                         sections=_ROUND_SECTIONS)
    elif isinstance(prim, schema.Capsule):
        # trimesh's capsule height is the distance between the cap centres
        mesh = trimesh.creation.capsule(height=prim.height, radius=prim.radius,
                                        count=[_CAPSULE_LATITUDE, _ROUND_SECTIONS])
    else:
        raise TypeError(f"not a primitive: {type(prim).__name__}")
    mesh = _centred(mesh)
    mesh.metadata["source"] = f"primitive {prim.type}"
    return mesh


def rotation_matrix(rotation_deg) -> np.ndarray:
    """(3, 3) float64 rotation for XYZ Euler angles (degrees): R = Rz @ Ry @ Rx."""
    ax, ay, az = np.radians(np.asarray(rotation_deg, dtype=np.float64).reshape(3))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform_matrix(scale=1.0, rotation_deg=(0.0, 0.0, 0.0), position=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) float64 homogeneous matrix T @ R @ S (scale, then rotate, then translate).

    scale: float or (3,) per-axis factors (-).  rotation_deg: (3,) XYZ Euler angles
    (degrees).  position: (3,) translation (m).
    """
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(rotation_deg) @ np.diag(s)
    m[:3, 3] = np.asarray(position, dtype=np.float64).reshape(3)
    return m


def transform_mesh(mesh: trimesh.Trimesh, scale=1.0, rotation_deg=(0.0, 0.0, 0.0),
                   position=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """A transformed copy of ``mesh``: scale, then XYZ-Euler rotation, then translation.

    See :func:`transform_matrix` for the arguments; the input mesh is not modified.
    """
    out = mesh.copy()
    out.apply_transform(transform_matrix(scale, rotation_deg, position))
    return out
