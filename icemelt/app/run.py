"""The run loop: frames, outputs, checkpoints, resume and signals.

:class:`Run` owns a :class:`~icemelt.sim.solver.Simulation` and, when it writes to disk, a
:class:`~icemelt.io.RunDir`. ``icemelt run`` calls :meth:`Run.run`; the viewer calls
:meth:`Run.advance` once per drawn frame (with no run folder). Per frame it writes, in
this order: the particle files and pictures of the frame (every ``output.every``
frames), the frame's line in log.jsonl, so the log never names a frame whose files
are missing, then the checkpoint (every ``output.checkpoint_every`` frames, at the
end and when stopped), from which a resume drops the log lines after it.

Signals (:class:`StopSignals`): a first SIGINT (Ctrl-C), SIGTERM or SIGHUP asks the
run to stop after the frame in progress; it then saves a checkpoint and returns
status ``interrupted`` with the signal's number (exit codes 128 + signal). A second
SIGINT interrupts at once (KeyboardInterrupt); the last checkpoint stays as it was.
"""
from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, List, Optional
from icemelt import runtime
from icemelt.export.interop import InteropExports
from icemelt.export.interop import remove_stale as remove_stale_exports
from icemelt.io import checkpoint, frame_record
from icemelt.io.checkpoint import CheckpointError
from icemelt.render import FrameOutputs, remove_stale_outputs
from icemelt.render.frames import FRAMES_DIR
from icemelt.scene import resolved_yaml
from icemelt.sim.solver import Simulation, SimulationBlowUp

log = logging.getLogger(__name__)

#: --export names: particle files (npz, ply = particle PLY point cloud) and surface
#: meshes per kind (mesh-ply, obj); see docs/cli.md.
PARTICLE_FORMATS = ("npz", "ply")
MESH_EXPORTS = ("mesh-ply", "obj")
#: --export names of files for other tools: a USD stage, a ParaView (VTK) series.
INTEROP_EXPORTS = ("usd", "vtk")
#: Signals that ask a run to stop after its frame.
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


class StopSignals:
    """While active, a first SIGINT, SIGTERM or SIGHUP only records itself in
    :attr:`signum`, so the run can finish its frame and save a checkpoint; a second
    SIGINT raises KeyboardInterrupt at once. Previous handlers are restored on exit.
    Outside the main thread it does nothing."""

    def __init__(self):
        self.signum: Optional[int] = None
        self._old = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = int(signum)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}


def numbered(folder: Path, suffix: Optional[str], up_to: int) -> List[Path]:
    """Files NNNNN<suffix> in ``folder`` with NNNNN <= up_to, in frame order."""
    if not folder.is_dir():
        return []
    found = [p for p in folder.iterdir() if p.stem.isdigit() and len(p.stem) >= 5
             and (suffix is None or p.suffix == suffix) and int(p.stem) <= up_to]
    return sorted(found, key=lambda p: (int(p.stem), p.suffix))


@dataclass
class RunResult:
    """How :meth:`Run.run` ended: ``status`` done, interrupted (by ``signum``) or blowup
    (``error`` the SimulationBlowUp); frames and steps of this call, its wall time (s)."""

    status: str
    frames: int
    steps: int
    wall: float
    signum: Optional[int] = None
    error: Optional[BaseException] = None
    video: Optional[Path] = None
    output_wall: float = 0.0  # s of wall spent writing pictures, meshes and files
    output_compile: float = 0.0  # s of output_wall that compiled kernels (first pictures)


@dataclass
class Progress:
    """What a progress callback sees after each frame."""

    frame: int
    n_frames: int
    time: float
    steps_per_s: float
    n_particles: int
    output_wall: float = 0.0  # s spent on pictures and files so far in this run


@dataclass
class _Written:
    logged: int = 0
    last_particles: Optional[int] = None
    checkpoint_frame: int = 0
    extra: dict = field(default_factory=dict)


class Run:
    """A scene simulated frame by frame into ``run_dir`` (a RunDir, or None to write
    nothing). ``state``: a checkpoint dict to resume from. ``profile`` synchronises
    the device after every stage (honest stage times on a GPU)."""

    def __init__(self, loaded, run_dir=None, *, state: Optional[dict] = None,
                 profile: bool = False, model=None):

        self.loaded = loaded
        self.scene = scene = loaded.scene
        self.run_dir = run_dir
        self.resumed = state is not None
        self.sim = Simulation(loaded, model, profile=profile)
        if state is not None:
            try:
                self.sim.load_state_dict(state)
            except (ValueError, KeyError) as e:
                where = run_dir.checkpoint if run_dir is not None else "checkpoint"
                scene_file = run_dir.scene_yaml if run_dir is not None else loaded.path
                raise CheckpointError(f"{where}: does not fit {scene_file} "
                                      f"({' '.join(str(e).split())})") from None
        self.n_frames = scene.time.n_frames
        self.every = scene.output.every
        self.formats = [f for f in scene.output.export if f in PARTICLE_FORMATS]
        self.written = _Written(logged=self.sim.frame, checkpoint_frame=self.sim.frame)
        self.outputs = None
        self.output_wall = 0.0  # s spent in the per-frame outputs (pictures, meshes, files)
        self.output_compile = 0.0  # s of it spent compiling kernels
        self._log = None
        if run_dir is not None:


            interop = InteropExports(loaded, run_dir.root,
                                     [f for f in scene.output.export if f in INTEROP_EXPORTS],
                                     resume_frame=self.sim.frame if self.resumed else None)
            self.outputs = FrameOutputs(
                loaded, run_dir.root, render=scene.render.mode, model=self.sim.model,
                mesh_formats=[f for f in scene.output.export if f in MESH_EXPORTS],
                interop=interop)

    # -- set-up of the run folder -------------------------------------------------------
    def open(self) -> None:
        """Prepare the run folder: a new run writes scene.yaml, frame 0 and a first
        checkpoint; a resumed one drops what lies after its checkpoint's frame."""

        rd, sim, w = self.run_dir, self.sim, self.written
        if self.resumed:
            start = sim.frame
            rd.truncate_log(start)
            rd.remove_particles_after(start)
            rd.write_scene(resolved_yaml(self.loaded))
            if self.outputs.renderer is not None:  # video.mp4 of the whole run
                self.outputs.pngs = numbered(rd.root / FRAMES_DIR, ".png", start)
            parts = numbered(rd.particles, None, start)
            w.last_particles = int(parts[-1].stem) if parts else None
            log.info("resuming %s from frame %d (t = %.4g s)", rd.root, start, sim.time)
        else:
            rd.create()
            remove_stale_outputs(rd.root)
            remove_stale_exports(rd.root)
            rd.write_scene(resolved_yaml(self.loaded))
            arrays = sim.particles.to_numpy()
            w.last_particles = 0 if rd.write_particles(0, arrays, sim.time, self.formats) else None
            if self.outputs.active:
                t_out = time.perf_counter()
                self._write_outputs(0, arrays)
                self.output_wall += time.perf_counter() - t_out
            checkpoint.write_checkpoint(rd.checkpoint, sim.state_dict())
        w.checkpoint_frame = w.logged = sim.frame
        self._log = rd.open_log(append=self.resumed)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    # -- one frame ----------------------------------------------------------------------
    def advance(self, stop: Optional[StopSignals] = None) -> int:
        """Simulate one output frame and write what is due (a checkpoint too when
        ``stop`` was requested meanwhile); returns its steps."""

        sim = self.sim
        t0 = time.perf_counter()
        steps = sim.advance_frame()
        if self.run_dir is None:
            sim.timers.reset()
            return steps
        diag = sim.diagnostics()
        stages = sim.timers.reset()
        t_out = time.perf_counter()
        picture = None
        if (self.formats or self.outputs.active) and sim.frame % self.every == 0:
            arrays = sim.particles.to_numpy()
            if self.formats:
                self.run_dir.write_particles(sim.frame, arrays, sim.time, self.formats)
                self.written.last_particles = sim.frame
            picture = self._picture_record(self._write_outputs(sim.frame, arrays))
        now = time.perf_counter()
        stages["output"] = now - t_out
        self._log.write(frame_record(
            frame=sim.frame, time=sim.time, dt=sim.dt, steps=steps, total_steps=sim.steps,
            diagnostics=diag, stages=stages, wall_time=now - t0, picture=picture))
        self.written.logged = sim.frame
        # The checkpoint last: a resume starts from it and drops the log lines after
        # it, so a write that fails at any point of this frame (its files, its log
        # line, the checkpoint) leaves a folder that resumes into the same log.
        ckpt_every = self.scene.output.checkpoint_every
        stopping = stop is not None and stop.requested
        if sim.frame % ckpt_every == 0 or sim.frame == self.n_frames or stopping:
            checkpoint.write_checkpoint(self.run_dir.checkpoint, sim.state_dict())
            self.written.checkpoint_frame = sim.frame
        self.output_wall += time.perf_counter() - t_out
        return steps

    def _write_outputs(self, frame: int, arrays) -> list:
        """The frame's pictures and meshes (returns the files written); the kernels
        compiled meanwhile (the first pictures) are counted in output_compile."""

        c0 = runtime.compile_seconds()
        try:
            return self.outputs.write(frame, arrays)
        finally:
            self.output_compile += runtime.compile_seconds() - c0

    def _picture_record(self, written) -> Optional[dict]:
        """log.jsonl's ``picture`` entry of a frame whose picture was written: its file,
        the render mode and, for path tracing, whether it was denoised."""
        renderer = self.outputs.renderer
        pngs = [p for p in written if Path(p).suffix == ".png"]
        if renderer is None or not pngs:
            return None
        record = {"file": str(Path(pngs[-1]).relative_to(self.run_dir.root)), "mode": renderer.mode}
        if renderer.mode == "path":
            record["denoised"] = bool(renderer.denoised)
        return record

    def run(self, progress: Optional[Callable[[Progress], None]] = None,
            stop: Optional[StopSignals] = None) -> RunResult:
        """Frames up to the scene's frame count; stops early on ``stop.requested``.

        A blow-up returns status ``blowup`` (the last good checkpoint stays); a second
        Ctrl-C propagates KeyboardInterrupt."""

        sim = self.sim
        stop = stop if stop is not None else StopSignals()
        t_start = time.perf_counter()
        steps0, frames0, out0 = sim.steps, sim.frame, self.output_wall
        comp0 = self.output_compile
        sim.timers.reset()
        result = lambda status, **kw: RunResult(  # noqa: E731
            status=status, frames=sim.frame - frames0, steps=sim.steps - steps0,
            wall=time.perf_counter() - t_start, output_wall=self.output_wall - out0,
            output_compile=self.output_compile - comp0, **kw)
        try:
            while sim.frame < self.n_frames and not stop.requested:
                self.advance(stop)
                if progress is not None:
                    rate = (sim.steps - steps0) / max(time.perf_counter() - t_start, 1e-9)
                    progress(Progress(frame=sim.frame, n_frames=self.n_frames, time=sim.time,
                                      steps_per_s=rate, n_particles=sim.n,
                                      output_wall=self.output_wall - out0))
        except SimulationBlowUp as e:
            return result("blowup", error=e)
        finally:
            self.close()
        if stop.requested:
            return result("interrupted", signum=stop.signum)
        t_video = time.perf_counter()
        video = self.outputs.finish(self.scene.time.fps / self.every)
        self.output_wall += time.perf_counter() - t_video
        return result("done", video=video)

    def written_summary(self) -> str:
        """One phrase: what the run folder holds (log, particle files)."""
        w = self.written
        parts = (f"particles up to frame {w.last_particles}" if w.last_particles is not None
                 else "no particle files")
        return f"{self.run_dir.root} holds the log up to frame {w.logged} and {parts}"
