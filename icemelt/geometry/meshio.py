"""Loading triangle meshes and making them fit for solid voxelization.

:func:`load_mesh` reads obj, ply, stl, off, glb and gltf files (a scene file is
flattened into one mesh with its node transforms applied).  :func:`prepare_mesh`
checks a mesh is a closed, positive-volume solid and repairs what it safely can:

* duplicate vertices are merged and degenerate faces dropped (STL soups, seams);
* holes bounded by 3 or 4 edges are closed (``trimesh.repair.fill_holes`` without
  fans, which would be wrong for non-convex holes) when the patch is flat; larger or
  non-flat holes raise ``MeshError`` (a box missing one triangle or one whole face
  is repaired; a box missing a vertex's umbrella of faces is not);
* inconsistent face winding is fixed per connected body with outward normals;
  a consistently wound mesh with negative total volume is inverted.  A consistently
  wound mesh is otherwise left alone, so inward-facing inner shells (cavities) stay.

Every failure is a :class:`MeshError` with a one-line message naming the source.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import trimesh

log = logging.getLogger(__name__)

SUPPORTED_FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf")
# A closed mesh whose volume is below this fraction of its largest extent cubed is flat.
_FLAT_VOLUME_FRACTION = 1e-9
# Faces filling one hole must have normals this close (1 - cos angle) to count as flat.
_FILL_COPLANAR_TOL = 1e-6


class MeshError(ValueError):
    """A mesh file or mesh that cannot be turned into a solid (message is one line)."""


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    text = text if len(text) <= 160 else text[:157] + "..."
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def mesh_name(mesh: trimesh.Trimesh) -> str:
    """The file a mesh came from (set by :func:`load_mesh`), else ``'<mesh>'``."""
    meta = getattr(mesh, "metadata", None) or {}
    return str(meta.get("source") or meta.get("file_path") or meta.get("file_name") or "<mesh>")


#: Leading bytes of common files that are not meshes, and what they are.
_NOT_MESH_MAGIC = ((b"\x89PNG\r\n\x1a\n", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
                   (b"GIF87a", "a GIF image"), (b"GIF89a", "a GIF image"),
                   (b"BM", "a BMP image"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
                   (b"%PDF", "a PDF document"), (b"PK\x03\x04", "a zip archive"),
                   (b"\x1f\x8b", "a gzip archive"), (b"\x7fELF", "a program (ELF)"),
                   (b"#?RADIANCE", "an HDR image"), (b"v/1\x01", "an EXR image"))
#: Formats that are text files (binary ply and stl exist, obj, off and gltf are text).
_TEXT_FORMATS = ("obj", "off", "gltf")


def _sniff(path: Path, ext: str) -> None:
    """Raise MeshError when the file's first bytes show it is not a ``ext`` mesh: a
    known other format (image, archive), or binary bytes in a text format."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise MeshError(f"{path}: cannot read file: {e.strerror or e}") from None
    name = ext.upper()
    for magic, what in _NOT_MESH_MAGIC:
        if head.startswith(magic):
            raise MeshError(f"{path}: not a valid {name} mesh: the file is {what}")
    if ext in _TEXT_FORMATS:
        try:
            head.decode("utf-8")
            binary = b"\x00" in head
        except UnicodeDecodeError as e:
            binary = e.start < len(head) - 4  # not a character cut at the end of the block
        if binary:
            raise MeshError(f"{path}: not a valid {name} mesh: {name} files are text, this file "
                            f"holds binary data")


def _flatten(loaded, path: Path) -> trimesh.Trimesh:
    """One Trimesh from whatever ``trimesh.load`` returned (Scene geometry concatenated)."""
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if not parts:
            raise MeshError(f"{path}: file contains no triangle faces")
        return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
    if isinstance(loaded, trimesh.Trimesh):
        return loaded
    raise MeshError(f"{path}: file holds a {type(loaded).__name__}, not a triangle mesh")


def _check_finite(mesh: trimesh.Trimesh, path: Path) -> None:
    """Raise MeshError naming the first vertex with a NaN or infinite coordinate."""
    bad = ~np.isfinite(np.asarray(mesh.vertices, np.float64)).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        xyz = ", ".join(f"{c:g}" for c in np.asarray(mesh.vertices)[i])
        n = int(bad.sum())
        many = f"{n} vertices have" if n > 1 else "a vertex has"
        raise MeshError(f"{path}: {many} NaN or infinite coordinates, the first is vertex "
                        f"{i + 1} of the file (1-based, as OBJ counts): ({xyz})")


def load_mesh(path) -> trimesh.Trimesh:
    """Read a triangle mesh file.

    path: str or Path of an obj/ply/stl/off/glb/gltf file; coordinates as stored (m).
    Returns a Trimesh with vertices (V, 3) float64 and faces (F, 3) int64;
    ``metadata['source']`` holds the path.  Raises :class:`MeshError` for a missing
    file, a directory, an unsupported extension, unreadable content or no faces.
    Watertightness is checked later, by :func:`prepare_mesh`.
    """
    path = Path(path)
    if not path.exists():
        raise MeshError(f"{path}: mesh file not found")
    if path.is_dir():
        raise MeshError(f"{path}: is a directory, not a mesh file")
    ext = path.suffix.lower().lstrip(".")
    if ext not in SUPPORTED_FORMATS:
        raise MeshError(f"{path}: unsupported mesh format '.{ext}' (use {', '.join(SUPPORTED_FORMATS)})")
    _sniff(path, ext)
    try:
        # unprocessed first: trimesh's processing drops NaN vertices with their faces,
        # which would leave a hole to report instead of the bad coordinates
        loaded = trimesh.load(str(path), file_type=ext, process=False)
        mesh = _flatten(loaded, path)
        _check_finite(mesh, path)
        mesh.process()
    except MeshError:
        raise
    except ImportError as err:  # trimesh's optional helpers: the file is not what it says
        raise MeshError(f"{path}: could not read it as a {ext.upper()} mesh (its reader needed "
                        f"the missing module {err.name or err}); is it really a {ext} file?") from err
    except Exception as err:  # trimesh raises many types on bad input; report one line
        raise MeshError(f"{path}: could not read {ext} file ({_one_line(err)})") from err
    if len(mesh.faces) == 0:
        raise MeshError(f"{path}: file contains no triangle faces")
    if not np.isfinite(mesh.vertices).all():
        raise MeshError(f"{path}: file has non-finite vertex coordinates")
    mesh.metadata["source"] = str(path)
    log.info("loaded %s: %d vertices, %d faces", path, len(mesh.vertices), len(mesh.faces))
    return mesh


def open_edge_count(mesh: trimesh.Trimesh) -> int:
    """Number of edges not shared by exactly two faces (0 for a closed manifold)."""
    if len(mesh.faces) == 0:
        return 0
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int(np.count_nonzero(counts != 2))


def _fill_is_flat(mesh: trimesh.Trimesh, n_old: int) -> bool:
    """True if the faces appended by a hole fill (index >= n_old) are pairwise coplanar.

    A 4-edge hole is filled by two triangles; if its boundary is not planar (or the
    diagonal is on the wrong side of a non-convex quad) the patch is watertight but
    cuts a wedge off the solid, so such a fill is refused.
    """
    pairs = mesh.face_adjacency
    new_pairs = pairs[(pairs >= n_old).all(axis=1)]
    if len(new_pairs) == 0:
        return True
    normals = mesh.face_normals
    dots = np.einsum("ij,ij->i", normals[new_pairs[:, 0]], normals[new_pairs[:, 1]])
    return bool((dots > 1.0 - _FILL_COPLANAR_TOL).all())


def _repair_topology(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Copy, merge vertices, drop degenerate/duplicate faces, fill flat 3- and 4-edge holes."""
    fixed = mesh.copy()
    fixed.merge_vertices()
    fixed.update_faces(fixed.nondegenerate_faces())
    fixed.update_faces(fixed.unique_faces())
    fixed.remove_unreferenced_vertices()
    if not fixed.is_watertight:
        n_old = len(fixed.faces)
        trimesh.repair.fill_holes(fixed)
        if not _fill_is_flat(fixed, n_old):
            raise MeshError(f"{name}: mesh is not watertight ({open_edge_count(mesh)} open edges) "
                            "and its holes are not flat, so they cannot be filled safely")
    return fixed


def _volume(mesh: trimesh.Trimesh) -> float:
    """Signed enclosed volume (m^3); quiet for flat meshes (trimesh divides by it)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(mesh.volume)


def _fix_orientation(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Make face winding consistent and the total volume positive (copy if changed)."""
    if not mesh.is_winding_consistent:
        log.warning("%s: inconsistent face winding; re-orienting each body outward", name)
        mesh = mesh.copy()
        trimesh.repair.fix_normals(mesh, multibody=True)
    if _volume(mesh) < 0:
        log.warning("%s: faces point inward; inverting the mesh", name)
        mesh = mesh.copy()
        mesh.invert()
    return mesh


def prepare_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Check (and if needed repair, on a copy) that ``mesh`` is a closed solid.

    mesh: Trimesh (m). Returns the input itself when it is already closed, consistently
    wound and of positive volume, else a repaired copy.  Raises :class:`MeshError` for
    no faces, non-finite vertices, open edges left after repair, or zero volume.
    """
    name = mesh_name(mesh) if isinstance(mesh, trimesh.Trimesh) else "<mesh>"
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{name}: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise MeshError(f"{name}: mesh has no faces")
    if not np.isfinite(mesh.vertices).all():
        raise MeshError(f"{name}: mesh has non-finite vertex coordinates")
    if not mesh.is_watertight:
        n_before = open_edge_count(mesh)
        mesh = _repair_topology(mesh, name)
        n_open = open_edge_count(mesh)
        if n_open or not mesh.is_watertight or len(mesh.faces) == 0:
            raise MeshError(f"{name}: mesh is not watertight ({n_open} open or non-manifold "
                            "edges after merging vertices and filling small holes); close it first")
        log.warning("%s: repaired %d open edges (merged vertices, filled holes)", name, n_before)
    mesh = _fix_orientation(mesh, name)
    extent = float(np.max(mesh.extents)) if len(mesh.vertices) else 0.0
    if not _volume(mesh) > _FLAT_VOLUME_FRACTION * extent**3 or extent == 0.0:
        raise MeshError(f"{name}: mesh encloses no volume (flat or degenerate)")
    return mesh
