"""``icemelt run``: a new run or ``--resume``, the run folder's lock, the progress bar,
the frames and the summary lines (docs/cli.md, "icemelt run"). Called by
:func:`icemelt.app.cli.cmd_run` once the arguments are checked."""
from __future__ import annotations

import logging
import sys

from icemelt import runtime
from icemelt.app.cli_args import UsageError
from icemelt.app.cli_common import (EXIT_BLOWUP, EXIT_OK, blowup_line, refuse_overlaps,
                                    scene_with_overrides, start_taichi)
from icemelt.app.interrupt import Interrupted, exit_code, signal_name
from icemelt.core.timing import process_seconds
from icemelt.io import RunDir, RunDirError
from icemelt.io.run_dir import SCENE_FILE
from icemelt.scene import load_scene
from icemelt.io.checkpoint import read_checkpoint
from icemelt.io.lock import RunLock
from icemelt.app.progress import StartTicker, cache_is_cold
from icemelt.app.run import Run
from icemelt.app.run import StopSignals
from icemelt.render.frames import full_quality_args
from tqdm import tqdm

log = logging.getLogger(__name__)


def _resume_hint(run_dir: RunDir) -> str:
    return f"resume with: icemelt run --resume {run_dir.root}"


def prepare_resume(args):
    """(loaded, run_dir, state, lock) of ``--resume RUN_DIR``, the folder's lock held
    before anything of it is read; raises the user errors."""

    if args.scene is not None:
        raise UsageError("give either SCENE or --resume RUN_DIR, not both")
    if args.out is not None:
        raise UsageError("--out cannot be used with --resume (the run continues in RUN_DIR)")
    run_dir = RunDir.existing(args.resume, need=(SCENE_FILE,))
    lock = RunLock.writer(run_dir.root, "icemelt run --resume")
    try:
        if not run_dir.checkpoint.is_file():
            raise RunDirError(f"{str(args.resume)!r} holds no {run_dir.checkpoint.name}; "
                              f"it cannot be resumed")
        loaded = load_scene(run_dir.scene_yaml)
        state = read_checkpoint(run_dir.checkpoint)
    except BaseException:
        lock.release()
        raise
    return loaded, run_dir, state, lock


def run_locked(args, loaded, run_dir, state, lock) -> int:
    """``icemelt run`` once a resumed run's folder is locked (``lock``); a new run takes
    the lock of its folder just before writing to it."""


    resume = state is not None
    loaded = scene_with_overrides(loaded, args.frames, None if resume else args.out, args.export,
                             args.render, args.checkpoint_every)
    scene = loaded.scene
    if run_dir is None:
        run_dir = RunDir.for_scene(scene.output.dir, loaded.name)
        earlier = run_dir.run_files()
        if earlier and not args.overwrite:
            hint = (f", or --resume {run_dir.root} to continue it"
                    if run_dir.checkpoint.is_file() else "")
            raise RunDirError(f"run folder {str(run_dir.root)!r} already holds a run "
                              f"({', '.join(earlier)}); use --overwrite to replace it{hint}")
    n_frames = scene.time.n_frames
    if resume and int(state["frame"]) >= n_frames:
        print(f"icemelt: {run_dir.root} is already at frame {int(state['frame'])} of "
              f"{n_frames}; nothing to do (use --frames N for more)")
        return EXIT_OK
    start_frame = int(state["frame"]) if resume else 0
    bar = tqdm(total=n_frames, initial=start_frame, desc=loaded.name, unit="frame",
               file=sys.stderr, disable=True if args.quiet else None, dynamic_ncols=True)
    ticker = None
    try:
        try:  # a signal before the run folder is touched abandons the run at once
            info = start_taichi(args.arch)
            ticker = StartTicker(bar, cache_is_cold(info.cache)).start()
            run = Run(loaded, run_dir, state=state, profile=args.profile)
            if args.strict:
                refuse_overlaps(loaded, run.sim.model.built)
        except Interrupted as e:
            bar.close()
            print(f"icemelt: interrupted ({e.name}) before the run started; nothing was "
                  f"written to {run_dir.root}", file=sys.stderr)
            return e.exit_code
        # a resumed run's folder is locked already; a new one's from here
        with lock if lock is not None else RunLock.writer(run_dir.root):
            return _drive_run(run, run_dir, info, bar, ticker)
    finally:
        if ticker is not None:
            ticker.stop()
        bar.close()


def _drive_run(run, run_dir, info, bar, ticker) -> int:
    """The frames of ``run`` with the progress bar, then the summary lines."""

    sim, loaded = run.sim, run.loaded
    n_frames = run.n_frames
    try:
        # from here a first signal lets open() and the frame in progress finish
        with StopSignals() as stop:
            run.open()
            log.info("running %s on %s: frames %d..%d, %d particles -> %s", loaded.name,
                     info.arch, sim.frame + 1, n_frames, sim.n, run_dir.root)

            def progress(p):
                # One bar for simulating and rendering: a frame's time includes its
                # picture, so tqdm's rate and ETA count both.
                ticker.stop()
                shown = f", pictures {p.output_wall:.0f} s" if p.output_wall >= 0.5 else ""
                bar.set_postfix_str(f"t={p.time:.3f} s, {p.n_particles} particles, "
                                    f"{p.steps_per_s:.0f} steps/s{shown}", refresh=False)
                bar.update(1)

            compile0 = runtime.compile_seconds()
            res = run.run(progress, stop)
    except KeyboardInterrupt as e:  # a second Ctrl-C
        ticker.stop()
        bar.close()
        print(f"icemelt: interrupted at frame {sim.frame}; {run.written_summary()}; "
              f"checkpoint of frame {run.written.checkpoint_frame}; {_resume_hint(run_dir)}",
              file=sys.stderr)
        return exit_code(e)
    ticker.stop()
    bar.close()
    if res.status == "blowup":
        print(f"{blowup_line(res.error)}; last good checkpoint {run_dir.checkpoint} (frame "
              f"{run.written.checkpoint_frame}); {run.written_summary()}", file=sys.stderr)
        return EXIT_BLOWUP
    if res.status == "interrupted":
        name = signal_name(res.signum) if res.signum else "signal"
        print(f"icemelt: interrupted after frame {sim.frame} of {n_frames}, checkpoint saved "
              f"({name}); {_resume_hint(run_dir)}", file=sys.stderr)
        return 128 + int(res.signum or 2)
    print(_summary_line(run, res, runtime.compile_seconds() - compile0, info))
    print(f"output: {run_dir.root}")
    print(_pictures_line(run, res))
    return EXIT_OK


def _summary_line(run, res, run_compile: float, info) -> str:
    """The totals of a finished run, counted from the process's start: start-up
    (imports, scene, particles, loading compiled kernels), compiling kernels,
    simulating, pictures and files."""
    sim = run.sim
    total = process_seconds()
    compiled = runtime.compile_seconds()
    simulate = max(res.wall - res.output_wall - (run_compile - res.output_compile), 0.0)
    pictures = max(run.output_wall - run.output_compile, 0.0)
    start_up = max(total - compiled - simulate - pictures, 0.0)
    n_moving = sim.built.counts["water"] + sim.built.counts["air"]
    kept = f"kept in {info.cache}" if info.cache else "not kept: no writable cache folder"
    kernels = (f"compiling kernels {compiled:.1f} s ({kept})" if compiled >= 0.05
               else "kernels loaded from the cache")
    return (f"icemelt: {res.frames} frame{'s' if res.frames != 1 else ''} ({sim.time:.4g} s "
            f"simulated), {res.steps} steps, {total:.1f} s from start: start-up {start_up:.1f} s, "
            f"{kernels}, simulate {simulate:.1f} s, pictures and files {pictures:.1f} s; "
            f"{n_moving * res.steps / max(simulate, 1e-9):.3g} particle-steps/s "
            f"({n_moving} moving particles)")


def _pictures_line(run, res) -> str:
    """The last line of a finished run: the video and how to render it again."""

    root = run.run_dir.root
    again = f"icemelt render {root} {full_quality_args()}"
    if res.video is not None:
        return f"video: {res.video}; full quality: {again}"
    if run.outputs is not None and run.outputs.renderer is not None:
        return f"pictures: {root / 'frames'}; full quality: {again}"
    if "npz" not in run.formats:
        return "no pictures (--render none) and no particle files to make them from (--export npz)"
    return f"no pictures (--render none); make them with: {again}"
