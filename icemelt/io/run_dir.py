"""The folder of one run, ``<out>/<scene name>/`` (docs/cli.md, "Run folder").

Layout::

    <out>/<scene>/
      scene.yaml              the fully-resolved scene the run used
      log.jsonl               one JSON object per simulated frame (see frame_record)
      particles/00000.npz     frame 0 is the initial state, then every output.every frames
      particles/00000.ply     when ply export is on
      checkpoint.npz          the latest full state (icemelt.io.checkpoint), for --resume

The command line refuses a new run into a folder that already holds one
(:meth:`RunDir.run_files`) unless told to overwrite it; a new run then overwrites
``scene.yaml`` and ``log.jsonl`` and removes the previous run's frame files
(``particles/NNNNN.npz|ply``), so the folder never mixes two runs. Other files in it
are left alone. A run folder is always one plain folder name below its parent
(:meth:`RunDir.for_scene`), so a run writes and deletes only inside it.
"""
from __future__ import annotations

import json
import logging
import math
import os
import re
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional

import numpy as np

from icemelt.io.checkpoint import CHECKPOINT_FILE
from icemelt.io.particles import without_walls, write_npz, write_ply
import yaml

log = logging.getLogger(__name__)

SCENE_FILE = "scene.yaml"
LOG_FILE = "log.jsonl"
PARTICLES_DIR = "particles"
#: Particle export formats and their writers.
WRITERS = {"npz": write_npz, "ply": write_ply}
_FRAME_FILE = re.compile(r"^(\d{5,})\.(npz|ply)$")



def _child(name: str) -> property:
    """A read-only path ``root / name`` of the run folder."""
    return property(lambda self: self.root / name, doc=f"RUN/{name}")

class RunDirError(ValueError):
    """The run folder cannot be used (message is one line)."""


class RunDir:
    """Paths of one run folder; :meth:`create` makes it on disk."""

    def __init__(self, root: Path):
        self.root = Path(root)

    @classmethod
    def for_scene(cls, out, name: str) -> "RunDir":
        """The run folder ``out/name``; raises RunDirError if a file blocks it or ``name``
        is not one plain folder name (creates nothing)."""
        if (not name or name.strip(" .") == "" or Path(name).name != name
                or any(c in name for c in "/\\\0")):
            raise RunDirError(f"run name {name!r} is not a plain folder name")
        out_p = Path(out).expanduser()
        if out_p.exists() and not out_p.is_dir():
            raise RunDirError(f"output folder {str(out)!r} is an existing file, not a folder")
        root = out_p / name
        if root.exists() and not root.is_dir():
            raise RunDirError(f"run folder {str(root)!r} is an existing file, not a folder")
        particles = root / PARTICLES_DIR
        if particles.exists() and not particles.is_dir():
            raise RunDirError(f"{str(particles)!r} is an existing file, not a folder")
        return cls(root)

    @classmethod
    def existing(cls, path, need: Iterable[str] = (SCENE_FILE,)) -> "RunDir":
        """An existing run folder holding the files ``need``; raises RunDirError naming
        the first thing missing (one line)."""
        root = Path(path).expanduser()
        if not root.exists():
            raise RunDirError(f"{str(path)!r}: run folder not found")
        if not root.is_dir():
            raise RunDirError(f"{str(path)!r} is a file, not a run folder written by icemelt run")
        for name in need:
            if not (root / name).is_file():
                raise RunDirError(f"{str(path)!r} is not a run folder written by icemelt run "
                                  f"(no {name} in it)")
        return cls(root)

    def run_files(self) -> List[str]:
        """Names of what an earlier run left here (scene.yaml, log.jsonl,
        checkpoint.npz, particles/NNNNN.*); empty for a new or unrelated folder."""
        found = [n for n in (SCENE_FILE, LOG_FILE, CHECKPOINT_FILE) if (self.root / n).exists()]
        if self.particles.is_dir():
            n_frames = sum(1 for p in self.particles.iterdir() if _FRAME_FILE.match(p.name))
            if n_frames:
                found.append(f"{n_frames} particle file{'s' if n_frames != 1 else ''}")
        return found

    checkpoint = _child(CHECKPOINT_FILE)
    scene_yaml = _child(SCENE_FILE)
    log_jsonl = _child(LOG_FILE)
    particles = _child(PARTICLES_DIR)

    def particle_file(self, frame: int, fmt: str) -> Path:
        return self.particles / f"{int(frame):05d}.{fmt}"

    def create(self) -> "RunDir":
        """Make the folders and remove frame files of an earlier run; raises RunDirError."""
        try:
            self.particles.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunDirError(f"cannot create run folder {str(self.root)!r}: "
                              f"{e.strerror or e}") from None
        stale = [p for p in self.particles.iterdir() if _FRAME_FILE.match(p.name) and p.is_file()]
        for p in stale:
            p.unlink()
        if stale:
            log.info("removed %d frame files of an earlier run in %s", len(stale), self.particles)
        return self

    def write_scene(self, text: str) -> Path:
        self.scene_yaml.write_text(text, encoding="utf-8")
        return self.scene_yaml

    def open_log(self, append: bool = False) -> "FrameLog":
        """The frame log; a new one, or (``append``) the existing one continued."""
        return FrameLog(self.log_jsonl, append=append)

    def truncate_log(self, frame: int) -> int:
        """Keep only the log records of frames up to ``frame`` (rewritten through a
        temporary file and a rename); returns how many stay."""
        records = read_log(self.log_jsonl) if self.log_jsonl.is_file() else []
        kept = [r for r in records if isinstance(r, dict) and int(r.get("frame", 0)) <= frame]
        tmp = self.log_jsonl.with_name(f".{LOG_FILE}.tmp{os.getpid()}")
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                for r in kept:
                    f.write(json.dumps(_jsonable(r), allow_nan=False) + "\n")
            os.replace(tmp, self.log_jsonl)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return len(kept)

    def remove_particles_after(self, frame: int) -> int:
        """Delete particle files of frames after ``frame`` (an abandoned run's tail)."""
        gone = 0
        if self.particles.is_dir():
            for p in self.particles.iterdir():
                m = _FRAME_FILE.match(p.name)
                if m and int(m.group(1)) > frame and p.is_file():
                    p.unlink()
                    gone += 1
        return gone

    def write_particles(self, frame: int, arrays: Mapping[str, np.ndarray], time: float,
                        formats: Iterable[str]) -> List[Path]:
        """Write frame ``frame`` in each format; ``arrays`` as from ``Particles.to_numpy()``."""
        formats = list(formats)
        if not formats:
            return []
        kept = without_walls(arrays)
        return [WRITERS[fmt](self.particle_file(frame, fmt), kept, time, frame) for fmt in formats]


def _jsonable(value):
    """Plain JSON values; NaN and infinities become null (strict JSON has none)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def frame_record(*, frame: int, time: float, dt: float, steps: int, total_steps: int,
                 diagnostics: Mapping, stages: Mapping[str, float], wall_time: float,
                 picture: Optional[Mapping] = None) -> Dict:
    """One ``log.jsonl`` line.

    Keys: frame (-), time (s, simulated), dt (s, the adaptive step at frame end),
    steps (this frame), total_steps, counts {kind: n}, mass {kind: kg}, total_mass (kg,
    water + ice + air), kinetic_energy (J), then every other diagnostic of the solver
    (thermal_energy J, mean_temperature {kind: degC}, melted_fraction -, ...), stages
    {stage: s wall time this frame}, wall_time (s, the whole frame including output),
    and for a frame whose picture was written, picture {file, mode, denoised} (denoised
    false when render.denoise is on but the denoiser could not be used).
    """
    record = {
        "frame": frame, "time": time, "dt": dt, "steps": steps, "total_steps": total_steps,
        "counts": diagnostics["counts"], "mass": diagnostics.get("mass", {}),
        "total_mass": diagnostics["total_mass"], "kinetic_energy": diagnostics["kinetic_energy"],
    }
    record.update({k: v for k, v in diagnostics.items() if k not in record})
    record.update({"stages": dict(stages), "wall_time": wall_time})
    if picture is not None:
        record["picture"] = dict(picture)
    return _jsonable(record)


class FrameLog:
    """Append-only ``log.jsonl``; every line is flushed, so a killed run keeps its log."""

    def __init__(self, path: Path, append: bool = False):
        self.path = Path(path)
        self._f = open(self.path, "a" if append else "w", encoding="utf-8")

    def write(self, record: Mapping) -> None:
        try:
            self._f.write(json.dumps(_jsonable(record), allow_nan=False) + "\n")
            self._f.flush()
        except OSError as e:
            if e.filename is None:  # a full disk names no file
                raise OSError(e.errno, e.strerror or str(e), str(self.path)) from e
            raise

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "FrameLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_scene_data(run_root) -> Dict:
    """The run's scene.yaml as plain data (the resolved scene icemelt run wrote), for
    tools that read a run without building it (plots, melt measures); raises
    RunDirError (one line) when it is missing or unreadable."""

    path = Path(run_root) / SCENE_FILE
    if not path.is_file():
        raise RunDirError(f"{str(run_root)!r} is not a run folder written by icemelt run "
                          f"(no {SCENE_FILE} in it)")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise RunDirError(f"{path}: unreadable ({type(e).__name__})") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path}: not a scene")
    return data


def read_log(path) -> List[Dict]:
    """All records of a ``log.jsonl`` (skips a last line cut off mid-write)."""
    out: List[Dict] = []
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break
            raise
    return out

