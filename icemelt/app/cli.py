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
from icemelt.app.cli_common import (EXIT_BLOWUP, EXIT_INTERRUPT, EXIT_IO, EXIT_OK, EXIT_USAGE,
                                    blowup_line, refuse_overlaps, start_taichi)
from icemelt.app.run_command import prepare_resume, run_locked
from icemelt.io import RunDirError
from icemelt.app.interrupt import exit_code, signal_name, signals_raise
from icemelt.scene import SceneError, load_scene
from icemelt.sim.builder import build_model
from icemelt.core.state import KIND_NAMES
from icemelt.sim.limits import (PEAK_MEMORY_LEAVES_OUT, peak_memory_parts, surface_bytes, voxelize_bytes)
from icemelt.app.bench import format_case, run_case
from icemelt.io.lock import RunLock
from icemelt.render.rerender import load_run
from icemelt.render import rerender_run
from icemelt.render.cluster import parse_cluster, render_on_cluster
from icemelt.export.interop import check_formats, export_run
from icemelt.io.plots import plot_run
from icemelt.io.slices import plot_air_slices
from icemelt.render.raster import vulkan_available
from icemelt.app.viewer import Viewer, display_problem
from icemelt.sim.solver import SimulationBlowUp
from icemelt.sim.builder import OVERLAP_LOGGER
from icemelt.geometry.meshio import MeshError
from icemelt.io.checkpoint import CheckpointError
from icemelt.export.errors import ExportError
from icemelt.render import RenderError

log = logging.getLogger(__name__)

#: The exit codes (docs/cli.md, "Exit codes"), named here for callers of :func:`main`.
__all__ = ["main", "EXIT_OK", "EXIT_IO", "EXIT_USAGE", "EXIT_BLOWUP", "EXIT_INTERRUPT"]



# ---------------------------------------------------------------------- helpers


def _load(scene_arg: Optional[str]):
    if scene_arg is not None:
        return load_scene(scene_arg)
    path = default_scene()
    if not path.is_file():
        raise UsageError(f"no SCENE given and the default scene {str(path)!r} does not exist")
    return load_scene(path)


# ---------------------------------------------------------------------- commands


def cmd_check(args) -> int:

    loaded = load_scene(args.scene)
    start_taichi(args.arch)
    p = build_model(loaded)
    if args.strict:
        refuse_overlaps(loaded, p.built)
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

    info = start_taichi(args.arch)
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads")
    # the medians are over all the timed steps: --repeat windows of --steps, back to back
    for n in args.particles:
        print(format_case(run_case(n, args.steps * args.repeat, warmup=5)), flush=True)
    return EXIT_OK


def cmd_run(args) -> int:
    resume = args.resume is not None
    if resume and args.overwrite:
        raise UsageError("--overwrite cannot be used with --resume (the run continues)")
    if resume:
        loaded, run_dir, state, lock = prepare_resume(args)
    else:
        (loaded, run_dir, state), lock = (_load(args.scene), None, None), None
    try:
        return run_locked(args, loaded, run_dir, state, lock)
    finally:
        if lock is not None:
            lock.release()


def cmd_render(args) -> int:

    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
    with RunLock.reader(args.run_dir, "icemelt render"):
        return _render(args)


def _render(args) -> int:

    t0 = time.perf_counter()
    if args.cluster is not None:

        res = render_on_cluster(args.run_dir, parse_cluster(args.cluster), mode=args.mode,
                                spp=args.spp, resolution=args.resolution, arch=args.arch)
    else:
        start_taichi(args.arch)
        res = rerender_run(args.run_dir, mode=args.mode, spp=args.spp, resolution=args.resolution)
    n = len(res.frames)
    print(f"icemelt: rendered {n} frame{'s' if n != 1 else ''} ({res.mode}) in "
          f"{time.perf_counter() - t0:.2f} s")
    print(f"output: {Path(args.run_dir) / 'frames'}" + (f", {res.video}" if res.video else ""))
    return EXIT_OK


def cmd_export(args) -> int:

    check_formats(args.format)
    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
    if "usd" in args.format:  # surfaces are marching cubes in Taichi
        start_taichi(args.arch)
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

    with RunLock.reader(args.run_dir, "icemelt plot"):
        files = plot_run(args.run_dir)
        files += plot_air_slices(args.run_dir, frames=args.slice_frames, axis=args.slice_axis,
                                 at=args.slice_at)
    print(f"icemelt: {len(files)} plots in {Path(args.run_dir) / 'plots'}: "
          f"{', '.join(p.name for p in files)}")
    return EXIT_OK


def cmd_view(args) -> int:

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
    start_taichi(args.arch)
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
        print(blowup_line(e), file=sys.stderr)
        return EXIT_BLOWUP
    finally:
        viewer.close()
    return EXIT_OK


# ---------------------------------------------------------------------- entry point


@contextlib.contextmanager
def _logging(verbose: bool, strict: bool = False):
    """INFO (verbose) or WARNING logs of the ``icemelt`` logger to stderr, for one call;
    ``strict`` silences the overlap warnings (they become the error of _refuse_overlaps)."""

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


def _user_errors() -> tuple:
    """Exceptions that mean bad input: one line on stderr, exit 2, no traceback."""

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
