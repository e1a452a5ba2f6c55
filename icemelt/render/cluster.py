"""Frames of a finished run rendered on a Ray cluster (``icemelt render RUN_DIR --cluster``).

The driver (the machine that runs ``icemelt render``) reads the run folder: the
scene, the particle files and the solid objects' meshes. Workers are Ray actors,
one per CPU the cluster offers (at most one per frame); each starts its own Taichi
through :func:`icemelt.runtime.init` with one CPU thread and keeps one
:class:`~icemelt.render.frames.FrameRenderer` for all its frames. Frames go out as
particle arrays and come back as 8-bit pictures, which the driver writes into the
run folder's frames/ as they arrive; it encodes video.mp4 at the end. Workers need
no access to the run folder, only icemelt installed (``pip install icemelt[cluster]``
on every node; a local cluster gets the driver's ``sys.path`` for icemelt).

The sampler hashes (pixel, sample, seed), so a picture does not depend on which
worker or how many threads rendered it: the pixels equal those of the serial
``icemelt render``.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable, List, Optional, Sequence

from icemelt.render.frames import (FRAMES_DIR, FrameRenderer, RenderError, frame_png,
                                   output_folder, write_png)
from icemelt.render.rerender import RerenderResult, load_run, read_particle_file, run_video
from icemelt.sim.builder import object_meshes
from icemelt import runtime
import socket

log = logging.getLogger(__name__)

#: ``--cluster`` values: ``ray`` (RAY_ADDRESS, a running local cluster, or a new
#: local one) or a Ray Client address ``ray://HOST:PORT``.
CLUSTER_HELP = "ray (local or RAY_ADDRESS) or ray://HOST:PORT"


def parse_cluster(text: str) -> Optional[str]:
    """Ray address of a ``--cluster`` value: None for ``ray`` (Ray's own choice)."""
    if text == "ray":
        return None
    if text.startswith("ray://") and len(text) > len("ray://"):
        return text
    raise RenderError(f"--cluster {text!r}: give {CLUSTER_HELP}")


#: Seconds to wait for a Ray Client address to accept a connection.
CONNECT_TIMEOUT_S = 10.0


def _ray():
    try:
        import ray  # optional: the cluster extra
    except ImportError as err:
        raise RenderError(f"--cluster needs Ray (pip install icemelt[cluster]): {err}") from None
    return ray


def _check_reachable(address: str) -> None:
    """Raise RenderError at once when nothing listens at a ``ray://HOST:PORT`` address
    (Ray Client itself waits 30 s and more before it gives up)."""

    host, _, port = address[len("ray://"):].rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        raise RenderError(f"--cluster {address!r}: give ray://HOST:PORT with a port number") from None
    try:
        with socket.create_connection((host.strip("[]") or "localhost", port_n),
                                      timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise RenderError(f"--cluster {address}: nothing answers there "
                          f"({e.strerror or e}); is the Ray head running, with its client "
                          f"port open?") from None


def _connect(ray, address: Optional[str]) -> None:
    """ray.init for the driver: a new local cluster or RAY_ADDRESS (address None), or
    the Ray Client ``address``; raises RenderError in one line when it cannot."""
    kw = {"include_dashboard": False, "log_to_driver": False}
    if address is None:
        kw["runtime_env"] = _local_runtime_env()
    else:
        _check_reachable(address)
        kw["address"] = address
    try:
        ray.init(**kw)
    except ValueError as e:
        if "ray[client]" in str(e):
            raise RenderError(f"--cluster {address}: Ray Client is not installed; pip install "
                              f"'icemelt[cluster]' (or 'ray[client]')") from None
        raise
    except ConnectionError as e:
        raise RenderError(f"--cluster {address}: could not connect to Ray "
                          f"({' '.join(str(e).split())})") from None


class FrameWorker:
    """One Ray actor's renderer: its own Taichi on ``arch`` and a FrameRenderer."""

    def __init__(self, loaded, mode: str, spp: Optional[int], resolution, meshes,
                 arch: str = "cpu", threads: int = 1):

        self.info = runtime.init(arch, threads=threads)
        self.renderer = FrameRenderer(loaded, mode, spp=spp, resolution=resolution, meshes=meshes)

    def render(self, frame: int, arrays):
        """(frame, (h, w, 3) uint8 picture, seconds per stage) of one frame's particles."""
        return frame, self.renderer.picture(arrays), dict(self.renderer.last_times)

    def close(self) -> None:
        """Stop Taichi, writing the worker's compiled kernels to the offline cache of
        its node (an actor is killed afterwards, which runs no exit hooks)."""

        self.renderer = None
        runtime.shutdown()


def _local_runtime_env() -> dict:
    """Workers of a cluster started here import icemelt from where the driver does."""
    root = str(Path(__file__).resolve().parents[2])
    paths = [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return {"env_vars": {"PYTHONPATH": os.pathsep.join(dict.fromkeys(paths))}}


def render_on_cluster(run_root, address: Optional[str] = None, *, mode: Optional[str] = None,
                      spp: Optional[int] = None, resolution: Optional[Sequence[int]] = None,
                      arch: str = "cpu", workers: Optional[int] = None,
                      on_frame: Optional[Callable[[int, Path], None]] = None) -> RerenderResult:
    """Render every particles/NNNNN.npz of ``run_root`` as Ray tasks, like
    :func:`~icemelt.render.rerender.rerender_run`. ``address``: None (Ray's default:
    RAY_ADDRESS, a running local cluster, else a new local one) or ``ray://HOST:PORT``.
    ``workers``: actors to start (default one per CPU of the cluster, at most one per
    frame). ``on_frame(frame, png)`` is called as each picture is written. Connects
    to Ray unless it is already initialised (then that connection is used and left
    open)."""
    ray = _ray()
    loaded, frames = load_run(run_root)
    output_folder(run_root, FRAMES_DIR)
    scene = loaded.scene
    if mode is None:
        mode = scene.render.mode if scene.render.mode != "none" else "path"

    meshes = object_meshes(loaded)
    own = not ray.is_initialized()
    if own:
        _connect(ray, address)
    try:
        n_cpu = int(ray.cluster_resources().get("CPU", 1))
        n = max(1, min(workers or n_cpu, len(frames)))
        actor = ray.remote(num_cpus=1)(FrameWorker)
        pool = [actor.remote(loaded, mode, spp, resolution, meshes, arch) for _ in range(n)]
        log.info("rendering %d frames on %d Ray workers (%s)", len(frames), n,
                 address or "local or RAY_ADDRESS")
        root = Path(run_root)
        (root / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
        pending = {}
        queue = list(frames)
        pngs = {}

        def submit(worker):
            frame, npz = queue.pop(0)
            pending[worker.render.remote(frame, read_particle_file(npz))] = worker

        for w in pool:
            if queue:
                submit(w)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            worker = pending.pop(done[0])
            try:
                frame, px, times = ray.get(done[0])
            except ray.exceptions.RayTaskError as err:
                cause = err.cause if isinstance(getattr(err, "cause", None), Exception) else err
                raise RenderError(f"a Ray worker failed: {' '.join(str(cause).split())[:300]}") from None
            pngs[frame] = write_png(frame_png(root, frame), px)
            log.info("rendered frame %d (%s, Ray) -> %s%s", frame, mode, pngs[frame],
                     "".join(f", {k} {v:.2f} s" for k, v in times.items()))
            if on_frame is not None:
                on_frame(frame, pngs[frame])
            if queue:
                submit(worker)
        ray.get([w.close.remote() for w in pool])
        for w in pool:
            ray.kill(w)
    finally:
        if own:
            ray.shutdown()
    ordered: List[Path] = [pngs[f] for f, _ in frames]
    return RerenderResult(frames=tuple(ordered), video=run_video(ordered, root, scene), mode=mode)
