"""The ``icemelt`` command line: parse arguments, load the scene, drive the frames.

Orchestration only: scene rules live in :mod:`icemelt.scene`, the physics in
:mod:`icemelt.solver`, every file format in :mod:`icemelt.io`. This is the one
module that prints; the library logs. See docs/cli.md for commands, flags, exit
codes and the output folder.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import math
import signal
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence

from icemelt import __version__, runtime
from icemelt.io import RunDir, RunDirError
from icemelt.io.run_dir import SCENE_FILE
from icemelt.run import INTEROP_EXPORTS, MESH_EXPORTS, PARTICLE_FORMATS
from icemelt.scene import SceneError, load_scene, with_overrides

log = logging.getLogger(__name__)

EXIT_OK, EXIT_IO, EXIT_USAGE, EXIT_BLOWUP, EXIT_INTERRUPT = 0, 1, 2, 3, 130
#: --export names: particle files (npz, ply = particle PLY point cloud), surface
#: meshes per kind (mesh-ply, obj) and files for other tools (usd, vtk); see docs/cli.md.
EXPORT_FORMATS = PARTICLE_FORMATS + MESH_EXPORTS + INTEROP_EXPORTS
RENDER_CHOICES = ("path", "raster", "none")
MAX_FRAMES = 1_000_000  # as scene.time.frames allows
_CPU_ARCHES = ("x64", "arm64")
_GPU_ARCHES = ("cuda", "vulkan", "metal", "opengl", "gles", "dx11", "dx12", "amdgpu")


def default_scene() -> Path:
    """The shipped default scene, in the ``scenes/`` folder of the source tree."""
    return Path(__file__).resolve().parents[1] / "scenes" / "dinosaur.yaml"


class UsageError(Exception):
    """A bad command line (message is one line)."""


class _Parser(argparse.ArgumentParser):
    """Argument errors raise UsageError instead of printing usage and exiting."""

    def error(self, message):
        raise UsageError(" ".join(str(message).split()))


def _frames(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= n <= MAX_FRAMES:
        raise argparse.ArgumentTypeError(f"must be between 1 and {MAX_FRAMES}, got {n}")
    return n


def _export(text: str) -> List[str]:
    names = [w.strip().lower() for w in text.split(",") if w.strip()]
    bad = [w for w in names if w not in EXPORT_FORMATS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown format {bad[0]!r} (choose from {', '.join(EXPORT_FORMATS)})" if bad
            else f"give a comma-separated list of {', '.join(EXPORT_FORMATS)}")
    return list(dict.fromkeys(names))


def _interop(text: str) -> List[str]:
    names = [w.strip().lower() for w in text.split(",") if w.strip()]
    bad = [w for w in names if w not in INTEROP_EXPORTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown format {(bad or [text])[0]!r} (choose from {', '.join(INTEROP_EXPORTS)})")
    return list(dict.fromkeys(names))


def build_parser() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--arch", choices=(runtime.AUTO,) + runtime.ARCHES, default=runtime.AUTO,
                        help="Taichi backend (default: auto = CUDA or Metal when found, else cpu)")
    common.add_argument("-v", "--verbose", action="store_true",
                        help="log progress of the library (INFO) to stderr")
    parser = _Parser(prog="icemelt", description="Particle simulation of ice melting in "
                     "air and water, on Taichi.")
    parser.add_argument("--version", action="version", version=f"icemelt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", parents=[common], help="simulate a scene and write its frames",
                         description="Simulate SCENE and write out/<scene name>/.")
    run.add_argument("scene", nargs="?", metavar="SCENE",
                     help=f"scene YAML file (default: the shipped {default_scene().name})")
    run.add_argument("--frames", type=_frames, metavar="N",
                     help="number of output frames (default: from the scene's time section)")
    run.add_argument("--out", metavar="DIR", help="parent folder of the run folder "
                     "(default: the scene's output.dir)")
    run.add_argument("--export", type=_export, metavar="FMT[,FMT]",
                     help="files per frame: npz, ply (particles), mesh-ply, obj (surface "
                          "meshes per kind), usd (run.usdc stage), vtk (ParaView series), "
                          "comma-separated (default: the scene's output.export)")
    run.add_argument("--render", choices=RENDER_CHOICES, default=None,
                     help="pictures per frame into frames/NNNNN.png and video.mp4: path "
                          "(path tracer), raster (GGUI preview) or none (default: the "
                          "scene's render.mode, none unless set)")
    run.add_argument("--checkpoint-every", type=_frames, metavar="K",
                     help="write checkpoint.npz every K frames, and at the end (default: the "
                          "scene's output.checkpoint_every, 10)")
    run.add_argument("--resume", metavar="RUN_DIR",
                     help="continue the run in RUN_DIR from its checkpoint.npz, with its "
                          "scene.yaml, up to the scene's frame count (or --frames N in all)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument("--profile", action="store_true",
                     help="synchronise the device after every solver stage, so the seconds "
                          "per stage in log.jsonl are exact on a GPU (slower)")
    run.set_defaults(func=cmd_run)

    check = sub.add_parser("check", parents=[common],
                           help="validate a scene and print its size and time step",
                           description="Load and voxelize SCENE without simulating it.")
    check.add_argument("scene", metavar="SCENE", help="scene YAML file")
    check.set_defaults(func=cmd_check)

    render = sub.add_parser("render", parents=[common],
                            help="render a finished run again, without simulating",
                            description="Render RUN_DIR/particles/NNNNN.npz into "
                            "RUN_DIR/frames/NNNNN.png (and video.mp4) with RUN_DIR/scene.yaml.")
    render.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    render.add_argument("--spp", type=_frames, metavar="N",
                        help="samples per pixel (default: the scene's render.spp)")
    render.add_argument("--resolution", type=_frames, nargs=2, metavar=("W", "H"),
                        help="picture size in pixels (default: the scene's render.resolution)")
    render.add_argument("--mode", choices=("path", "raster"), default=None,
                        help="path (path tracer) or raster (GGUI preview) (default: the "
                             "run's render.mode, path when that is none)")
    render.add_argument("--cluster", metavar="RAY", default=None,
                        help="render the frames as Ray tasks: ray (a local cluster, or the "
                             "one RAY_ADDRESS names) or ray://HOST:PORT (needs icemelt[cluster])")
    render.set_defaults(func=cmd_render)

    export = sub.add_parser("export", parents=[common],
                            help="write USD or VTK files of a finished run, without simulating",
                            description="Write RUN_DIR/run.usdc (usd) or RUN_DIR/particles.pvd "
                            "and vtk/NNNNN.vtp (vtk) from RUN_DIR/particles/NNNNN.npz and "
                            "RUN_DIR/scene.yaml.")
    export.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    export.add_argument("--format", type=_interop, required=True, metavar="FMT[,FMT]",
                        help="usd, vtk or both, comma-separated")
    export.set_defaults(func=cmd_export)

    view = sub.add_parser("view", parents=[common], help="watch a scene in an interactive window",
                          description="Simulate SCENE in a Taichi GGUI window: mouse orbits, "
                          "pans and zooms; keys: space pause, n step, r reset, c colour, "
                          "m surfaces, e emitters, arrows move the first emitter.")
    view.add_argument("scene", nargs="?", metavar="SCENE",
                      help=f"scene YAML file (default: the shipped {default_scene().name})")
    view.add_argument("--resolution", type=_frames, nargs=2, metavar=("W", "H"),
                      default=None, help="window size in pixels (default: 1280 720)")
    view.add_argument("--offscreen", action="store_true",
                      help="no window: draw --frames N frames into --out DIR/view_NNNNN.png")
    view.add_argument("--frames", type=_frames, metavar="N", default=None,
                      help="with --offscreen: frames to simulate and draw (default: 10)")
    view.add_argument("--out", metavar="DIR", default=None,
                      help="with --offscreen: folder of the pictures (default: view/)")
    view.set_defaults(func=cmd_view)

    plot = sub.add_parser("plot", parents=[common], help="plot a run's log.jsonl",
                          description="Write PNG plots of RUN_DIR/log.jsonl against simulated "
                          "time into RUN_DIR/plots/: melted fraction, thermal energy, mean "
                          "temperature and particles per kind, wall time per stage.")
    plot.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    plot.set_defaults(func=cmd_plot)

    bench = sub.add_parser("bench", parents=[common], help="print throughput figures",
                           description="Time the full solver step on dam-break tanks of "
                           "N water particles (see docs/performance.md).")
    bench.add_argument("--particles", type=_frames, nargs="+", metavar="N",
                       default=[100_000], help="water particles per case (default: 100000)")
    bench.add_argument("--steps", type=_frames, default=30, metavar="S",
                       help="steps per timed window (default: 30)")
    bench.add_argument("--repeat", type=_frames, default=3, metavar="R",
                       help="timed windows per case, the fastest is shown (default: 3)")
    bench.set_defaults(func=cmd_bench)
    return parser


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
    from icemelt.solver import plan
    from icemelt.state import KIND_NAMES

    loaded = load_scene(args.scene)
    _start_taichi(args.arch)
    p = plan(loaded)
    tcfg = loaded.scene.time
    n_frames = tcfg.n_frames
    duration = n_frames / tcfg.fps
    steps = max(n_frames, math.ceil(duration / p.dt0 - 1e-9))
    counts = p.built.counts
    out = [f"scene: {loaded.name} ({loaded.path})", "particles:"]
    for kind in list(KIND_NAMES) + ["wall"]:
        out.append(f"  {kind:<6} {counts.get(kind, 0):>10d}")
    out.append(f"  {'total':<6} {p.built.n:>10d}")
    out += [
        f"spacing: {p.params.spacing:.6g} m",
        f"h: {p.params.h:.6g} m (kernel support)",
        f"sound speed: {p.params.sound_speed:.6g} m/s",
        f"first dt: {p.dt0:.4g} s",
        f"frames: {n_frames} at {tcfg.fps:g} fps ({duration:.6g} s simulated)",
        f"steps: about {steps} (duration / first dt)",
        f"memory: {p.memory_bytes / 1e6:.1f} MB estimated ({p.grid_cells} grid cells)",
    ]
    print("\n".join(out))
    return EXIT_OK


def cmd_bench(args) -> int:
    from icemelt.bench import format_case, run_case

    info = _start_taichi(args.arch)
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads")
    for n in args.particles:
        print(format_case(run_case(n, args.steps, warmup=5, repeat=args.repeat)), flush=True)
    return EXIT_OK


def _resume_hint(run_dir: RunDir) -> str:
    return f"resume with: icemelt run --resume {run_dir.root}"


def _prepare_resume(args):
    """(loaded, run_dir, state) of ``--resume RUN_DIR``; raises the user errors."""
    from icemelt.io.checkpoint import read_checkpoint

    if args.scene is not None:
        raise UsageError("give either SCENE or --resume RUN_DIR, not both")
    if args.out is not None:
        raise UsageError("--out cannot be used with --resume (the run continues in RUN_DIR)")
    run_dir = RunDir.existing(args.resume, need=(SCENE_FILE,))
    if not run_dir.checkpoint.is_file():
        raise RunDirError(f"{str(args.resume)!r} holds no {run_dir.checkpoint.name}; "
                          f"it cannot be resumed")
    loaded = load_scene(run_dir.scene_yaml)
    state = read_checkpoint(run_dir.checkpoint)
    return loaded, run_dir, state


def _blowup_line(e) -> str:
    return (f"icemelt: error: {' '.join(str(e).split())} [stage {e.stage}, frame {e.frame}, "
            f"{e.n_bad} bad particles]")


def cmd_run(args) -> int:
    from tqdm import tqdm

    from icemelt.run import Run, StopSignals

    resume = args.resume is not None
    if resume:
        loaded, run_dir, state = _prepare_resume(args)
    else:
        loaded, run_dir, state = _load(args.scene), None, None
    loaded = _with_overrides(loaded, args.frames, None if resume else args.out, args.export,
                             args.render, args.checkpoint_every)
    scene = loaded.scene
    if run_dir is None:
        run_dir = RunDir.for_scene(scene.output.dir, loaded.name)
    n_frames = scene.time.n_frames
    if resume and int(state["frame"]) >= n_frames:
        print(f"icemelt: {run_dir.root} is already at frame {int(state['frame'])} of "
              f"{n_frames}; nothing to do (use --frames N for more)")
        return EXIT_OK
    info = _start_taichi(args.arch)
    run = Run(loaded, run_dir, state=state, profile=args.profile)
    sim = run.sim
    run.open()
    log.info("running %s on %s: frames %d..%d, %d particles -> %s", loaded.name, info.arch,
             sim.frame + 1, n_frames, sim.n, run_dir.root)
    bar = tqdm(total=n_frames, initial=sim.frame, desc=loaded.name, unit="frame",
               file=sys.stderr, disable=True if args.quiet else None, dynamic_ncols=True)

    def progress(p):
        # One bar for simulating and rendering: a frame's time includes its picture,
        # so tqdm's rate and ETA count both.
        shown = f", pictures {p.output_wall:.0f} s" if p.output_wall >= 0.5 else ""
        bar.set_postfix_str(f"t={p.time:.3f} s, {p.n_particles} particles, "
                            f"{p.steps_per_s:.0f} steps/s{shown}", refresh=False)
        bar.update(1)

    try:
        with StopSignals() as stop:
            res = run.run(progress, stop)
    except KeyboardInterrupt:
        bar.close()
        print(f"icemelt: interrupted at frame {sim.frame}; {run.written_summary()}; "
              f"checkpoint of frame {run.written.checkpoint_frame}; {_resume_hint(run_dir)}",
              file=sys.stderr)
        return EXIT_INTERRUPT
    bar.close()
    if res.status == "blowup":
        print(f"{_blowup_line(res.error)}; last good checkpoint {run_dir.checkpoint} (frame "
              f"{run.written.checkpoint_frame}); {run.written_summary()}", file=sys.stderr)
        return EXIT_BLOWUP
    if res.status == "interrupted":
        name = signal.Signals(res.signum).name if res.signum else "signal"
        print(f"icemelt: interrupted after frame {sim.frame} of {n_frames}, checkpoint saved "
              f"({name}); {_resume_hint(run_dir)}", file=sys.stderr)
        return 128 + int(res.signum or 2)
    n_moving = sim.built.counts["water"] + sim.built.counts["air"]
    print(f"icemelt: {res.frames} frame{'s' if res.frames != 1 else ''} ({sim.time:.4g} s "
          f"simulated), {res.steps} steps, {res.wall:.2f} s wall, "
          f"{n_moving * res.steps / max(res.wall, 1e-9):.3g} particle-steps/s "
          f"({n_moving} moving particles); simulate {res.wall - res.output_wall:.1f} s, "
          f"pictures and files {res.output_wall:.1f} s")
    print(f"output: {run_dir.root}")
    print(_pictures_line(run, res))
    return EXIT_OK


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
    from icemelt.render import rerender_run
    from icemelt.render.frames import load_run

    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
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
    from icemelt.io.interop import check_formats, export_run
    from icemelt.render.frames import load_run

    check_formats(args.format)
    load_run(args.run_dir)  # a bad RUN_DIR fails before Taichi starts
    if "usd" in args.format:  # surfaces are marching cubes in Taichi
        _start_taichi(args.arch)
    t0 = time.perf_counter()
    res = export_run(args.run_dir, args.format)
    n = len(res.frames)
    print(f"icemelt: exported {n} frame{'s' if n != 1 else ''} ({', '.join(res.files)}) in "
          f"{time.perf_counter() - t0:.2f} s")
    print(f"output: {', '.join(str(p) for p in res.files.values())}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from icemelt.io.plots import plot_run

    files = plot_run(args.run_dir)
    print(f"icemelt: {len(files)} plots in {Path(args.run_dir) / 'plots'}: "
          f"{', '.join(p.name for p in files)}")
    return EXIT_OK


def cmd_view(args) -> int:
    from icemelt.render.raster import vulkan_available
    from icemelt.render.viewer import Viewer, display_available
    from icemelt.solver import SimulationBlowUp

    if not args.offscreen and (args.frames is not None or args.out is not None):
        raise UsageError("--frames and --out go with --offscreen")
    loaded = _load(args.scene)
    if not args.offscreen and not display_available():
        raise UsageError("no display (DISPLAY / WAYLAND_DISPLAY not set) for the viewer "
                         "window; use icemelt run --render raster for offscreen pictures, "
                         "or icemelt view --offscreen")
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
def _logging(verbose: bool):
    """INFO (verbose) or WARNING logs of the ``icemelt`` logger to stderr, for one call."""
    logger = logging.getLogger("icemelt")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("icemelt: %(levelname)s: %(message)s"))
    old_level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO if verbose else logging.WARNING)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)


def _user_errors() -> tuple:
    """Exceptions that mean bad input: one line on stderr, exit 2, no traceback."""
    from icemelt.geometry.meshio import MeshError
    from icemelt.io.checkpoint import CheckpointError
    from icemelt.io.interop import ExportError
    from icemelt.render import RenderError

    return (UsageError, SceneError, MeshError, runtime.BackendUnavailable, RunDirError,
            RenderError, CheckpointError, ExportError)


def _fail(err, code: int = EXIT_USAGE) -> int:
    print(f"icemelt: error: {' '.join(str(err).split())}", file=sys.stderr)
    return code


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except UsageError as e:
        return _fail(e)
    except SystemExit as e:  # --help, --version
        return int(e.code or 0)
    user_errors = _user_errors()
    with _logging(args.verbose):
        try:
            return args.func(args)
        except user_errors as e:
            return _fail(e)
        except OSError as e:
            where = f" {e.filename}" if getattr(e, "filename", None) else ""
            return _fail(f"I/O error{where}: {e.strerror or e}", EXIT_IO)
        except KeyboardInterrupt:
            print("icemelt: interrupted", file=sys.stderr)
            return EXIT_INTERRUPT
