"""Surface mesh files of one output frame: ``<run>/meshes/<kind>_<frame>.obj|ply``.

Written with trimesh's exporters: PLY as ``binary_little_endian`` with float32
vertex coordinates (m) and, when the mesh has them, vertex normals; OBJ as text
with 8 significant digits and ``vn`` normals. Vertices are in metres, z up. A
file is written to a temporary name and renamed, so an interrupted run never
leaves half a mesh behind. An empty mesh (no particles of that kind) still gives
a valid file with no vertices.
"""
from __future__ import annotations

from pathlib import Path

import trimesh

from icemelt.io.atomic import atomic_write

MESHES_DIR = "meshes"
#: Mesh file formats, by suffix.
FORMATS = ("obj", "ply")


def mesh_path(run_root, kind: str, frame: int, fmt: str) -> Path:
    """``<run_root>/meshes/<kind>_<frame:05d>.<fmt>``; fmt is ``obj`` or ``ply``."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown mesh format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if not kind or any(c in kind for c in "/\\\0") or kind in (".", ".."):
        raise ValueError(f"kind must be a plain name, got {kind!r}")
    if int(frame) < 0:
        raise ValueError(f"frame must be >= 0, got {frame}")
    return Path(run_root) / MESHES_DIR / f"{kind}_{int(frame):05d}.{fmt}"


def _encode(mesh: trimesh.Trimesh, fmt: str) -> bytes:
    if fmt == "ply":
        return trimesh.exchange.ply.export_ply(mesh, encoding="binary")
    if len(mesh.faces) == 0:
        # trimesh writes "v" and "f" lines without numbers for an empty mesh.
        return b"# empty surface\n"
    text = trimesh.exchange.obj.export_obj(mesh, include_color=False, include_texture=False)
    return text.encode("utf-8")


def write_mesh(path, mesh: trimesh.Trimesh) -> Path:
    """Write ``mesh`` (vertices in m) to ``path``; the format comes from the suffix.

    Creates the parent folder. Returns the path written.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"cannot write a mesh as {path.suffix!r}; use one of "
                         f"{', '.join('.' + f for f in FORMATS)}")
    data = _encode(mesh, fmt)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda f: f.write(data))
