"""Particle files of one output frame: ``.npz`` (numpy) and ``.ply`` (point cloud).

Both hold the particles of the scene's objects and water blocks; domain-wall
particles (``obj == -1``) are left out, they never move and would dominate the
file. Files are written to a temporary name and renamed, so an interrupted run
never leaves a half-written frame behind.

npz arrays (N = particles written):
  x (N, 3) float32 m, v (N, 3) float32 m/s, kind (N,) int32 (index into
  ``kind_names``), obj (N,) int32 scene object index, rho (N,) float32 kg/m^3,
  p (N,) float32 Pa, T (N,) float32 degC, h (N,) float32 J/kg (specific enthalpy from
  ice at the melting point), body (N,) int32 rigid ice body (-1 for none; files of
  older runs lack it), time () float64 s, frame () int64, kind_names (4,) str.

PLY: ``binary_little_endian 1.0``, one ``vertex`` element with
  float x y z (m), float vx vy vz (m/s), uchar kind, int obj;
and ``comment time <s>``, ``comment frame <n>`` and ``comment kind ...`` (the kind
names) lines in the header.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Tuple

import numpy as np

from icemelt.io.atomic import atomic_write
from icemelt.core.state import KIND_NAMES

#: Arrays copied from ``Particles.to_numpy()`` into a frame file.
NPZ_FIELDS = ("x", "v", "kind", "obj", "rho", "p", "T", "h")
#: Copied too when present (``Particles.to_numpy()`` has them).
OPTIONAL_FIELDS = ("body",)

PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                      ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"),
                      ("kind", "u1"), ("obj", "<i4")])
_PLY_TYPES = {"<f4": "float", "u1": "uchar", "<i4": "int"}
_PLY_NUMPY = {"float": "<f4", "float32": "<f4", "uchar": "u1", "uint8": "u1",
              "int": "<i4", "int32": "<i4", "double": "<f8", "float64": "<f8",
              "char": "i1", "int8": "i1", "short": "<i2", "int16": "<i2",
              "ushort": "<u2", "uint16": "<u2", "uint": "<u4", "uint32": "<u4"}


def without_walls(arrays: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """The frame fields of ``arrays`` (as from ``Particles.to_numpy()``), walls removed."""
    keep = np.asarray(arrays["obj"]) >= 0
    names = NPZ_FIELDS + tuple(k for k in OPTIONAL_FIELDS if k in arrays)
    return {k: np.ascontiguousarray(np.asarray(arrays[k])[keep]) for k in names}


def write_npz(path, arrays: Dict[str, np.ndarray], time: float, frame: int) -> Path:
    """Write one frame as ``.npz`` (see module docstring); ``arrays`` already filtered."""
    data = {k: np.asarray(arrays[k]) for k in NPZ_FIELDS + OPTIONAL_FIELDS if k in arrays}
    data["time"] = np.float64(time)
    data["frame"] = np.int64(frame)
    data["kind_names"] = np.array(KIND_NAMES)
    atomic_write(path, lambda f: np.savez(f, **data))
    return Path(path)


def ply_header(n: int, time: float, frame: int) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", "comment creator icemelt",
             f"comment time {time!r}", f"comment frame {int(frame)}",
             f"comment kind 0..{len(KIND_NAMES) - 1} = {' '.join(KIND_NAMES)}",
             f"element vertex {int(n)}"]
    for name in PLY_DTYPE.names:
        lines.append(f"property {_PLY_TYPES[PLY_DTYPE[name].str.lstrip('|')]} {name}")
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def write_ply(path, arrays: Dict[str, np.ndarray], time: float, frame: int) -> Path:
    """Write one frame as a binary PLY point cloud; ``arrays`` already filtered."""
    x = np.asarray(arrays["x"], dtype=np.float32).reshape(-1, 3)
    v = np.asarray(arrays["v"], dtype=np.float32).reshape(-1, 3)
    rec = np.empty(len(x), dtype=PLY_DTYPE)
    for c, name in enumerate("xyz"):
        rec[name] = x[:, c]
        rec["v" + name] = v[:, c]
    rec["kind"] = np.asarray(arrays["kind"]).astype(np.uint8)
    rec["obj"] = np.asarray(arrays["obj"]).astype(np.int32)

    def write(f):
        f.write(ply_header(len(rec), time, frame))
        f.write(rec.tobytes())

    atomic_write(path, write)
    return Path(path)


def read_ply(path) -> Tuple[Dict[str, str], np.ndarray]:
    """Read a binary little-endian PLY vertex element (as written by :func:`write_ply`).

    Returns (comments as ``{key: rest of line}``, structured vertex array).
    Raises ValueError for anything else.
    """
    data = Path(path).read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{path}: only binary_little_endian 1.0 PLY is read")
    comments, fields, n, seen = {}, [], None, False
    for line in header[1:]:
        words = line.split()
        if not words:
            continue
        if words[0] == "comment" and len(words) > 1:
            comments[words[1]] = " ".join(words[2:])
        elif words[0] == "element":
            if seen:
                raise ValueError(f"{path}: only a single vertex element is read")
            if words[1:2] != ["vertex"] or len(words) != 3:
                raise ValueError(f"{path}: expected 'element vertex N', got {line!r}")
            n, seen = int(words[2]), True
        elif words[0] == "property":
            if len(words) != 3 or words[1] not in _PLY_NUMPY:
                raise ValueError(f"{path}: unsupported property line {line!r}")
            fields.append((words[2], _PLY_NUMPY[words[1]]))
    if n is None:
        raise ValueError(f"{path}: no vertex element")
    dtype = np.dtype(fields)
    body = data[end + len(b"end_header\n"):]
    if len(body) != n * dtype.itemsize:
        raise ValueError(f"{path}: body has {len(body)} bytes, header says "
                         f"{n} x {dtype.itemsize}")
    return comments, np.frombuffer(body, dtype=dtype, count=n)
