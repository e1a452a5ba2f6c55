"""``checkpoint.npz``: the full state of a run, enough to continue it bit for bit.

The file holds :meth:`icemelt.sim.solver.Simulation.state_dict` (numpy arrays and
scalars) plus ``format_version``. It is written through a temporary file in the same
folder and ``os.replace``, so a run killed while writing keeps the previous
checkpoint intact. Reading checks every array (:func:`validate_state`) before the
state goes near the solver: a bad kind index would address memory out of bounds.
"""
from __future__ import annotations

import logging
import zipfile
from pathlib import Path
from typing import Dict, Mapping

import numpy as np

from icemelt.io.atomic import atomic_write
from icemelt.core.state import KIND_NAMES

log = logging.getLogger(__name__)

CHECKPOINT_FILE = "checkpoint.npz"
FORMAT_VERSION = 1
#: Keys every checkpoint must hold (those of Simulation.state_dict).
REQUIRED = ("x", "v", "h", "T", "m", "kind", "obj", "flags", "time", "frame", "steps", "dt",
            "initial_ice_mass")


class CheckpointError(ValueError):
    """A checkpoint cannot be read or does not fit (message is one line)."""


def write_checkpoint(path, state: Mapping) -> Path:
    """Write ``state`` (name -> array or scalar) atomically to ``path``; returns ``path``."""
    path = Path(path)
    arrays = {k: np.asarray(v) for k, v in state.items()}
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    atomic_write(path, lambda f: np.savez(f, **arrays), sync=True, suffix=".npz")
    log.info("checkpoint of frame %s written to %s", int(arrays["frame"]), path)
    return path


def read_checkpoint(path) -> Dict:
    """The state saved by :func:`write_checkpoint`: arrays stay numpy arrays, 0-d values
    become Python scalars. Raises CheckpointError for a missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint (run folders of icemelt run hold "
                              f"{CHECKPOINT_FILE})")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: not a checkpoint (not an npz archive)")
    try:
        with np.load(path, allow_pickle=False) as d:
            data = {k: d[k] for k in d.files}
    except Exception as e:  # zipfile.BadZipFile, ValueError, OSError ...
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: "
                              f"{' '.join(str(e).split())})") from None
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise CheckpointError(f"{path}: not a checkpoint (no {', '.join(missing)})")
    problem = validate_state(data)
    if problem:
        raise CheckpointError(f"{path}: not a valid checkpoint ({problem})")
    out: Dict = {}
    for k, v in data.items():
        out[k] = v.item() if v.ndim == 0 else v
    return out


#: Per-particle arrays: name -> (trailing shape, "f" float or "i" integer, lowest value).
_PER_PARTICLE = {"x": ((3,), "f", None), "v": ((3,), "f", None), "h": ((), "f", None),
                 "T": ((), "f", None), "tc": ((), "f", 0.0), "m": ((), "f", 0.0), "kind": ((), "i", 0),
                 "obj": ((), "i", -1), "flags": ((), "i", 0), "body": ((), "i", -1)}
#: Scalars: name -> ("f" float or "i" integer, lowest value, whether the lowest is excluded).
_SCALARS = {"time": ("f", 0.0, False), "frame": ("i", 0, False), "steps": ("i", 0, False),
            "dt": ("f", 0.0, True), "initial_ice_mass": ("f", 0.0, False),
            "next_body_id": ("i", -1, False), "format_version": ("i", 1, False),
            "dt_limit": ("i", 0, False)}


def _number_kind(a: np.ndarray) -> str:
    if a.dtype == np.bool_:
        return "b"
    if np.issubdtype(a.dtype, np.integer):
        return "i"
    return "f" if np.issubdtype(a.dtype, np.floating) else "?"


def validate_state(data: Mapping) -> str:
    """What is wrong with a checkpoint's arrays (name -> numpy array), or "" when they
    can be loaded: shapes (N, 3) / (N,) alike, integer kinds 0..3 and indices, finite
    floats, non-negative masses, frame and steps >= 0, time >= 0, dt > 0."""

    n = None
    for name, (tail, kind, lowest) in _PER_PARTICLE.items():
        if name not in data:
            continue
        a = np.asarray(data[name])
        if n is None:
            n = a.shape[0] if a.ndim else -1
        if a.shape != (n,) + tail or n < 0:
            want = ", ".join(["N"] + [str(t) for t in tail])
            return f"{name} has shape {a.shape}, expected ({want}) with N = {n}"
        got = _number_kind(a)
        if got != kind and not (kind == "f" and got == "i"):
            return f"{name} holds {a.dtype} values, expected {'integers' if kind == 'i' else 'numbers'}"
        if kind == "f" and not np.isfinite(a).all():
            return f"{name} holds non-finite values"
        if lowest is not None and a.size and a.min() < lowest:
            return f"{name} holds {a.min()}, below {lowest}"
    if "kind" in data and np.asarray(data["kind"]).size:
        top = int(np.asarray(data["kind"]).max())
        if top >= len(KIND_NAMES):
            return f"kind holds {top}, not a kind (0..{len(KIND_NAMES) - 1})"
    if "body_q" in data:   # rigid bodies' orientations (quaternions), one row per body slot
        q = np.asarray(data["body_q"])
        if q.ndim != 2 or q.shape[1] != 4 or _number_kind(q) != "f" or not np.isfinite(q).all():
            return f"body_q has shape {q.shape} / {q.dtype}, expected finite (M, 4) numbers"
    for name, (kind, lowest, strict) in _SCALARS.items():
        if name not in data:
            continue
        a = np.asarray(data[name])
        got = _number_kind(a)
        if a.ndim != 0 or (got != kind and not (kind == "f" and got == "i")):
            return f"{name} is not a single {'whole number' if kind == 'i' else 'number'}"
        v = a.item()
        if not np.isfinite(v) or v < lowest or (strict and v == lowest):
            return f"{name} is {v}, expected {'>' if strict else '>='} {lowest}"
    return ""


def checkpoint_frame(path) -> int:
    """The frame a checkpoint file holds, or -1 when there is none or it is unreadable."""
    try:
        return int(read_checkpoint(path)["frame"])
    except CheckpointError:
        return -1
