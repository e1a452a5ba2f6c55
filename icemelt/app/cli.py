"""The ``icemelt`` command line: parse arguments, load the scene, drive the frames.

Orchestration only: scene rules live in :mod:`icemelt.scene`, the physics in
:mod:`icemelt.sim.solver`, every file format in :mod:`icemelt.io`. This is the one
module that prints; the library logs. See docs/cli.md for commands, flags, exit
codes and the output folder.
"""
from __future__ import annotations

import contextlib
import logging
import math
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence

from icemelt import runtime
from icemelt.app.cli_args import UsageError, build_parser, default_scene
from icemelt.io import RunDir, RunDirError
from icemelt.app.interrupt import Interrupted, exit_code, signal_name, signals_raise
from icemelt.io.run_dir import SCENE_FILE
from icemelt.scene import SceneError, load_scene, with_overrides
from icemelt.core.timing import process_seconds

log = logging.getLogger(__name__)

EXIT_OK, EXIT_IO, EXIT_USAGE, EXIT_BLOWUP, EXIT_INTERRUPT = 0, 1, 2, 3, 130
_CPU_ARCHES = ("x64", "arm64")
_GPU_ARCHES = ("cuda", "vulkan", "metal", "opengl", "gles", "dx11", "dx12", "amdgpu")


# ---------------------------------------------------------------------- helpers


def _start_taichi(arch: str) -> runtime.RuntimeInfo:
    """Reuse a running Taichi if it is already on ``arch``; otherwise (re)start it."""
    want = runtime.default_arch() if arch == runtime.AUTO else arch
    cur = runtime.current()
    if cur is not None and (cur.arch == want or (want == "cpu" and cur.arch in _CPU_ARCHES)
                            or (want == "gpu" and cur.arch in _GPU_ARCHES)):
        return cur
    return runtime.init(arch)  # "auto" falls back to the CPU with a warning


def _with_overrides(loaded, frames: Optional[int], out: Optional[str],
                    export: Optional[List[str]], render: Optional[str] = None,
                    checkpoint_every: Optional[int] = None):
    """``loaded`` with the command line's --frames/--out/--export/--render/--checkpoint-every
    written into the scene and validated like the file, so scene.yaml records what was run."""
    return with_overrides(loaded, {
        "time.frames": frames, "output.dir": None if out is None else str(out),
        "output.export": None if export is None else list(export), "render.mode": render,
        "output.checkpoint_every": checkpoint_every}, source="command line")


def _load(scene_arg: Optional[str]):
    if scene_arg is not None:
        return load_scene(scene_arg)
    path = default_scene()
    if not path.is_file():
        raise UsageError(f"no SCENE given and the default scene {str(path)!r} does not exist")
    return load_scene(path)


# ---------------------------------------------------------------------- commands


def cmd_check(args) -> int:
    from icemelt.sim.builder import build_model
    from icemelt.core.state import KIND_NAMES

    loaded = load_scene(args.scene)
    _start_taichi(args.arch)
    p = build_model(loaded)
    if args.strict:
        _refuse_overlaps(loaded, p.built)
    tcfg = loaded.scene.time
    n_frames = tcfg.n_frames
    duration = n_frames / tcfg.fps
    steps = max(n_frames, math.ceil(duration / p.dt0 - 1e-9))
    counts = p.built.counts
    out = [f"scene: {loaded.name} ({loaded.path})", "particles:"]
    for kind in list(KIND_NAMES) + ["wall"]:
        out.append(f"  {kind:<6} {counts.get(kind, 0):>10d}")
    out.append(f"  {'total':<6} {p.built.n:>10d}")
    if p.built.overlaps:
        out.append("overlaps:")
        out += [f"  {ov.describe()}" for ov in p.built.overlaps]
    out += [
        f"spacing: {p.params.spacing:.6g} m",
        f"h: {p.params.h:.6g} m (kernel support)",
        f"sound speed: {p.params.sound_speed:.6g} m/s",
        f"first dt: {p.dt0:.4g} s",
        f"frames: {n_frames} at {tcfg.fps:g} fps ({duration:.6g} s simulated)",
        f"steps: about {steps} (duration / first dt)",
    ]
    out += _memory_lines(loaded, p)
    print("\n".join(out))
    return EXIT_OK


def _memory_lines(loaded, p) -> List[str]:
    """``icemelt check``'s estimate of the run's peak resident memory, part by part."""
    from icemelt.sim.limits import (PEAK_MEMORY_LEAVES_OUT, peak_memory_parts, surface_bytes,
                                voxelize_bytes)

    scene, file = loaded.scene, str(loaded.path)
    counts = p.built.counts
    set_up = max(voxelize_bytes(scene, p.object_meshes, file), surface_bytes(scene, file))
    parts = peak_memory_parts(scene, p.memory_bytes, p.built.n,
                              counts.get("ice", 0) + counts.get("water", 0), set_up)
    total = sum(b for _, b in parts)
    shown = ", ".join(f"{what} {b / 1e6:.1f} MB" + (f" ({p.grid_cells} grid cells)"
                                                      if what == "simulation fields" else "")
                      for what, b in parts)
    return [f"memory: {total / 1e6:.1f} MB peak estimated: {shown}",
            f"memory estimate leaves out {PEAK_MEMORY_LEAVES_OUT}"]


def cmd_bench(args) -> int:
    from icemelt.app.bench import format_case, run_case

    info = _start_taichi(args.arch)
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads")
    # the medians are over all the timed steps: --repeat windows of --steps, back to back
    for n in args.particles:
        print(format_case(run_case(n, args.steps * args.repeat, warmup=5)), flush=True)
    return EXIT_OK


def _resume_hint(run_dir: RunDir) -> str:
    return f"resume with: icemelt run --resume {run_dir.root}"


def _prepare_resume(args):
    """(loaded, run_dir, state, lock) of ``--resume RUN_DIR``, the folder's lock held
    before anything of it is read; raises the user errors."""
    from icemelt.io.checkpoint import read_checkpoint
    from icemelt.io.lock import RunLock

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


def _blowup_line(e) -> str:
    return (f"icemelt: error: {' '.join(str(e).split())} [stage {e.stage}, frame {e.frame}, "
            f"{e.n_bad} bad particles]")


def cmd_run(args) -> int:
    resume = args.resume is not None
    if resume and args.overwrite:
        raise UsageError("--overwrite cannot be used with --resume (the run continues)")
    if resume:
        loaded, run_dir, state, lock = _prepare_resume(args)
    else:
        (loaded, run_dir, state), lock = (_load(args.scene), None, None), None
    try:
        return _run_locked(args, loaded, run_dir, state, lock)
    finally:
        if lock is not None:
            lock.release()


def _run_locked(args, loaded, run_dir, state, lock) -> int:
    """``icemelt run`` once a resumed run's folder is locked (``lock``); a new run takes
    the lock of its folder just before writing to it."""
    from tqdm import tqdm

    from icemelt.io.lock import RunLock
    from icemelt.app.progress import StartTicker, cache_is_cold
    from icemelt.app.run import Run

    resume = state is not None
    loaded = _with_overrides(loaded, args.frames, None if resume else args.out, args.export,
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
            info = _start_taichi(args.arch)
            ticker = StartTicker(bar, cache_is_cold(info.cache)).start()
            run = Run(loaded, run_dir, state=state, profile=args.profile)
            if args.strict:
                _refuse_overlaps(loaded, run.sim.model.built)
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
    from icemelt.app.run import StopSignals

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
        print(f"{_blowup_line(res.error)}; last good checkpoint {run_dir.checkpoint} (frame "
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
    from icemelt.render.frames import full_quality_args

    root = run.run_dir.root
    again = f"icemelt render {root} {full_quality_args()}"
    if res.video is not None:
        return f"video: {res.video}; full quality: {again}"
    if run.outputs is not None and run.outputs.renderer is not None:
        return f"pictures: {root / 'frames'}; full quality: {again}"
    if "npz" not in run.formats:
        return "no pictures (--render none) and no particle files to make them from (--export npz)"
    return f"no pictures (--render none); make them with: {again}"


def cmd_render(args) -> int:
    from icemelt.io.lock import RunLock
    from icemelt.render.frames import load_run

    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
    with RunLock.reader(args.run_dir, "icemelt render"):
        return _render(args)


def _render(args) -> int:
    from icemelt.render import rerender_run

    t0 = time.perf_counter()
    if args.cluster is not None:
        from icemelt.render.cluster import parse_cluster, render_on_cluster

        res = render_on_cluster(args.run_dir, parse_cluster(args.cluster), mode=args.mode,
                                spp=args.spp, resolution=args.resolution, arch=args.arch)
    else:
        _start_taichi(args.arch)
        res = rerender_run(args.run_dir, mode=args.mode, spp=args.spp, resolution=args.resolution)
    n = len(res.frames)
    print(f"icemelt: rendered {n} frame{'s' if n != 1 else ''} ({res.mode}) in "
          f"{time.perf_counter() - t0:.2f} s")
    print(f"output: {Path(args.run_dir) / 'frames'}" + (f", {res.video}" if res.video else ""))
    return EXIT_OK


def cmd_export(args) -> int:
    from icemelt.export.interop import check_formats, export_run
    from icemelt.io.lock import RunLock
    from icemelt.render.frames import load_run

    check_formats(args.format)
    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
    if "usd" in args.format:  # surfaces are marching cubes in Taichi
        _start_taichi(args.arch)
    t0 = time.perf_counter()
    with RunLock.reader(args.run_dir, "icemelt export"):
        res = export_run(args.run_dir, args.format)
    n = len(res.frames)
    print(f"icemelt: exported {n} frame{'s' if n != 1 else ''} ({', '.join(res.files)}) in "
          f"{time.perf_counter() - t0:.2f} s")
    print(f"output: {', '.join(str(p) for p in res.files.values())}")
    return EXIT_OK


def cmd_plot(args) -> int:
    # matplotlib's own notes (a config folder it cannot write, as under a read-only
    # HOME, where it falls back to a temporary one) are no concern of the user's
    logging.getLogger("matplotlib").setLevel(logging.ERROR)
    from icemelt.io.lock import RunLock
    from icemelt.io.plots import plot_run
    from icemelt.io.slices import plot_air_slices

    with RunLock.reader(args.run_dir, "icemelt plot"):
        files = plot_run(args.run_dir)
        files += plot_air_slices(args.run_dir, frames=args.slice_frames, axis=args.slice_axis,
                                 at=args.slice_at)
    print(f"icemelt: {len(files)} plots in {Path(args.run_dir) / 'plots'}: "
          f"{', '.join(p.name for p in files)}")
    return EXIT_OK


def cmd_view(args) -> int:
    from icemelt.render.raster import vulkan_available
    from icemelt.app.viewer import Viewer, display_problem
    from icemelt.sim.solver import SimulationBlowUp

    if not args.offscreen and (args.frames is not None or args.out is not None):
        raise UsageError("--frames and --out go with --offscreen")
    loaded = _load(args.scene)
    problem = None if args.offscreen else display_problem()
    if problem is not None:
        raise UsageError(f"icemelt view needs a window and finds {problem}; start an X server "
                         f"(or connect with ssh -X), or draw offscreen with icemelt view "
                         f"--offscreen or icemelt run --render raster")
    ok, why = vulkan_available()
    if not ok:
        raise UsageError(f"the viewer needs a Vulkan device: {why}")
    _start_taichi(args.arch)
    resolution = tuple(args.resolution) if args.resolution else (1280, 720)
    viewer = Viewer(loaded, resolution, show_window=not args.offscreen)
    try:
        if args.offscreen:
            out = Path(args.out if args.out is not None else "view")
            if out.exists() and not out.is_dir():
                raise UsageError(f"--out {str(out)!r} is an existing file, not a folder")
            files = viewer.run_offscreen(args.frames or 10, out)
            print(f"icemelt: {len(files)} pictures in {out}")
        else:
            viewer.run()
    except SimulationBlowUp as e:
        print(_blowup_line(e), file=sys.stderr)
        return EXIT_BLOWUP
    finally:
        viewer.close()
    return EXIT_OK


# ---------------------------------------------------------------------- entry point


@contextlib.contextmanager
def _logging(verbose: bool, strict: bool = False):
    """INFO (verbose) or WARNING logs of the ``icemelt`` logger to stderr, for one call;
    ``strict`` silences the overlap warnings (they become the error of _refuse_overlaps)."""
    from icemelt.sim.builder import OVERLAP_LOGGER

    logger = logging.getLogger("icemelt")
    overlaps = logging.getLogger(OVERLAP_LOGGER)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("icemelt: %(levelname)s: %(message)s"))
    old_level, old_overlaps = logger.level, overlaps.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO if verbose else logging.WARNING)
    if strict:
        overlaps.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)
        overlaps.setLevel(old_overlaps)


def _refuse_overlaps(loaded, built) -> None:
    """``--strict``: the first overlap of two objects as the one error line (objects
    in water blocks are what water blocks are for)."""
    bad = [ov for ov in built.overlaps if not ov.in_water_block]
    if bad:
        more = len(bad) - 1
        raise SceneError(str(loaded.path), "objects", bad[0].describe()
                         + (f"; and {more} more overlap{'s' if more > 1 else ''}" if more else "")
                         + " (--strict)")


def _user_errors() -> tuple:
    """Exceptions that mean bad input: one line on stderr, exit 2, no traceback."""
    from icemelt.geometry.meshio import MeshError
    from icemelt.io.checkpoint import CheckpointError
    from icemelt.export.errors import ExportError
    from icemelt.render import RenderError

    return (UsageError, SceneError, MeshError, runtime.BackendUnavailable, RunDirError,
            RenderError, CheckpointError, ExportError)


def _fail(err, code: int = EXIT_USAGE) -> int:
    print(f"icemelt: error: {' '.join(str(err).split())}", file=sys.stderr)
    return code


COMMANDS = {"run": cmd_run, "check": cmd_check, "render": cmd_render, "export": cmd_export,
            "view": cmd_view, "plot": cmd_plot, "bench": cmd_bench}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    SIGINT, SIGTERM and SIGHUP end any command with one line and 128 + the signal's
    number (the run loop first finishes its frame and saves a checkpoint)."""
    with signals_raise():
        try:
            return _main(argv)
        except KeyboardInterrupt as e:
            name = signal_name(exit_code(e) - 128)
            print(f"icemelt: interrupted ({name})", file=sys.stderr)
            return exit_code(e)


def _main(argv: Optional[Sequence[str]]) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except UsageError as e:
        return _fail(e)
    except SystemExit as e:  # --help, --version
        return int(e.code or 0)
    user_errors = _user_errors()
    with _logging(args.verbose, getattr(args, "strict", False)):
        try:
            return COMMANDS[args.command](args)
        except user_errors as e:
            return _fail(e)
        except OSError as e:
            where = f" {e.filename}" if getattr(e, "filename", None) else ""
            return _fail(f"I/O error{where}: {e.strerror or e}", EXIT_IO)
