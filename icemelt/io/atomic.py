"""Files written whole or not at all: into a temporary file beside the target, then
renamed over it (``os.replace``, atomic on one file system), so a crash, a full disk
or a kill mid-write leaves the previous file (or none), never half of one.

Errors keep the contract of the command line (one line naming the file): an OSError
that names no file (a full disk raises ENOSPC from ``write``, which knows no path)
is raised again with the target's path.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator


def temporary_name(path: Path, suffix: str = "") -> Path:
    """``.<name>.tmp<pid><suffix>`` beside ``path`` (hidden, unique per process)."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}{suffix}")


@contextmanager
def named_errors(path) -> Iterator[None]:
    """Re-raise an OSError that names no file as one naming ``path``."""
    try:
        yield
    except OSError as e:
        if e.filename is None:
            raise OSError(e.errno, e.strerror or str(e), str(path)) from e
        raise


def atomic_write(path, write: Callable, *, sync: bool = False, suffix: str = "") -> Path:
    """Call ``write(f)`` on a temporary binary file beside ``path``, then rename it to
    ``path``; ``sync`` forces the data to disk first (fsync). The temporary file is
    removed on any failure. ``suffix``: for writers that pick a format by the file
    name's ending. Returns ``path``."""
    path = Path(path)
    tmp = temporary_name(path, suffix)
    try:
        with named_errors(path):
            with open(tmp, "wb") as f:
                write(f)
                if sync:
                    f.flush()
                    os.fsync(f.fileno())
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_file(path, write_to: Callable[[Path], None], *, suffix: str = "") -> Path:
    """Like :func:`atomic_write` for writers that take a file name: ``write_to(tmp)``
    writes the temporary file (``suffix`` keeps the ending a writer may need)."""
    path = Path(path)
    tmp = temporary_name(path, suffix)
    try:
        with named_errors(path):
            write_to(tmp)
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
