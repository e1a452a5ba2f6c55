"""One writer per run folder: an operating-system file lock on ``RUN/.icemelt.lock``.

``icemelt run`` (new or ``--resume``) holds the lock exclusively from before it
touches the folder until the process ends; a second writer is refused (exit 2) with
the folder and the holder's process id, which the holder writes into the file.
``render``, ``export`` and ``plot`` take it shared: several may read at once, and a
writer cannot start meanwhile; when a run is still writing the folder they go on
with what is there and say so in one warning.

The lock is ``flock(2)``: the kernel drops it when its process ends however it ends
(``kill -9``, a crash), so a stale lock cannot outlive its process. The file itself
stays; its content (the last writer's pid and command) is only read to name a
holder. Where ``fcntl`` is missing (Windows) no lock is taken.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Optional

from icemelt.io.run_dir import RunDirError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

log = logging.getLogger(__name__)

LOCK_FILE = ".icemelt.lock"


class RunFolderBusy(RunDirError):
    """Another process holds the run folder's lock (message is one line)."""


class RunLock:
    """The lock of one run folder; ``with RunLock.writer(root): ...``. Releasing it
    (``release``, leaving the ``with``) or ending the process frees it."""

    def __init__(self, root: Path, fd: Optional[int], shared: bool):
        self.root = Path(root)
        self._fd = fd
        self.shared = shared

    @classmethod
    def writer(cls, root, command: str = "icemelt run") -> "RunLock":
        """The exclusive lock of ``root`` (made if missing); raises RunFolderBusy
        naming the holder when another process writes or reads the folder."""
        root = Path(root)
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunDirError(f"cannot create run folder {str(root)!r}: "
                              f"{e.strerror or e}") from None
        if fcntl is None:
            return cls(root, None, shared=False)
        fd = _open(root)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            if holder:
                raise RunFolderBusy(f"run folder {str(root)!r} is being written by another "
                                    f"icemelt process ({holder}); wait for it to end or use "
                                    f"another --out") from None
            raise RunFolderBusy(f"run folder {str(root)!r} is being read by another icemelt "
                                f"process (render, export or plot); wait for it to end") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}, {command}\n".encode(), 0)
        return cls(root, fd, shared=False)

    @classmethod
    def reader(cls, root, command: str) -> "RunLock":
        """The shared lock of ``root``, or, while a run still writes the folder, no lock
        and one warning that ``command`` works on what is there so far."""
        root = Path(root)
        if fcntl is None or not root.is_dir():
            return cls(root, None, shared=True)
        try:
            fd = _open(root)
        except RunDirError:  # a read-only run folder: nobody writes it
            return cls(root, None, shared=True)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            log.warning("%s is still being written (%s): %s works on the frames written so "
                        "far", root, holder or "another icemelt run", command)
            return cls(root, None, shared=True)
        return cls(root, fd, shared=True)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            if not self.shared:
                os.ftruncate(self._fd, 0)  # no stale holder named after a clean end
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _open(root: Path) -> int:
    try:
        return os.open(root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise RunDirError(f"cannot open the lock file of {str(root)!r}: "
                          f"{e.strerror or e}") from None


def _holder(fd: int) -> str:
    """What the lock file says of its writer ("pid 123, icemelt run") while that
    process lives, else "" (the lock is then held by readers)."""
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
        pid = int(text.split(",")[0].split()[1])
        os.kill(pid, 0)
    except (OSError, ValueError, IndexError):
        return ""
    return text
