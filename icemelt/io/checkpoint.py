"""``checkpoint.npz``: the full state of a run, enough to continue it bit for bit.

The file holds :meth:`icemelt.solver.Simulation.state_dict` (numpy arrays and
scalars) plus ``format_version``. It is written through a temporary file in the same
folder and ``os.replace``, so a run killed while writing keeps the previous
checkpoint intact.
"""
from __future__ import annotations

import logging
import os
import zipfile
from pathlib import Path
from typing import Dict, Mapping

import numpy as np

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
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    arrays = {k: np.asarray(v) for k, v in state.items()}
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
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
    out: Dict = {}
    for k, v in data.items():
        out[k] = v.item() if v.ndim == 0 else v
    return out


def checkpoint_frame(path) -> int:
    """The frame a checkpoint file holds, or -1 when there is none or it is unreadable."""
    try:
        return int(read_checkpoint(path)["frame"])
    except CheckpointError:
        return -1
