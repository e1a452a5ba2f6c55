"""The ``icemelt`` command line's arguments: the parser, its checks and the errors
it raises. :mod:`icemelt.app.cli` runs the commands; docs/cli.md describes every flag.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import List

from icemelt import __version__, runtime
from icemelt.app.run import INTEROP_EXPORTS, MESH_EXPORTS, PARTICLE_FORMATS

#: --export names: particle files (npz, ply = particle PLY point cloud), surface
#: meshes per kind (mesh-ply, obj) and files for other tools (usd, vtk); see docs/cli.md.
EXPORT_FORMATS = PARTICLE_FORMATS + MESH_EXPORTS + INTEROP_EXPORTS
RENDER_CHOICES = ("path", "raster", "none")
MAX_FRAMES = 1_000_000  # as scene.time.frames allows


def default_scene() -> Path:
    """The shipped default scene, in the ``scenes/`` folder of the source tree."""
    return Path(__file__).resolve().parents[2] / "scenes" / "dinosaur.yaml"


class UsageError(Exception):
    """A bad command line (message is one line)."""


class _Parser(argparse.ArgumentParser):
    """Argument errors raise UsageError instead of printing usage and exiting."""

    def error(self, message):
        raise UsageError(" ".join(str(message).split()))


def _whole(text: str, most: int, unit: str = "") -> int:
    """A whole number in 1 .. most, or ArgumentTypeError naming ``unit``."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number{unit and ' of ' + unit}, "
                                         f"got {text!r}") from None
    if not 1 <= n <= most:
        raise argparse.ArgumentTypeError(f"must be between 1 and {most}{unit and ' ' + unit}, "
                                         f"got {n}")
    return n


def _frames(text: str) -> int:
    return _whole(text, MAX_FRAMES)


#: Largest picture side in pixels (as render.resolution allows).
MAX_PIXELS = 16384


def _pixels(text: str) -> int:
    return _whole(text, MAX_PIXELS, "pixels")


def _format_list(text: str, choices) -> List[str]:
    """Comma-separated names out of ``choices``, each once, in the order given."""
    names = [w.strip().lower() for w in text.split(",") if w.strip()]
    bad = [w for w in names if w not in choices]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown format {bad[0]!r} (choose from {', '.join(choices)})" if bad
            else f"give a comma-separated list of {', '.join(choices)}")
    return list(dict.fromkeys(names))


def _export(text: str) -> List[str]:
    return _format_list(text, EXPORT_FORMATS)


def _frame_list(text: str) -> List[int]:
    try:
        frames = [int(w) for w in text.split(",") if w.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"give comma-separated frame numbers such as 0,60,120, got {text!r}") from None
    if not frames or any(not 0 <= f <= MAX_FRAMES for f in frames):
        raise argparse.ArgumentTypeError(
            f"give comma-separated frame numbers between 0 and {MAX_FRAMES}, got {text!r}")
    return frames


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _interop(text: str) -> List[str]:
    return _format_list(text, INTEROP_EXPORTS)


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
    run.add_argument("--overwrite", action="store_true",
                     help="replace the run already in out/<scene name>/ (without it, a "
                          "folder holding a run is refused)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument("--strict", action="store_true",
                     help="refuse a scene whose objects overlap (exit 2) instead of warning")
    run.add_argument("--profile", action="store_true",
                     help="synchronise the device after every solver stage, so the seconds "
                          "per stage in log.jsonl are exact on a GPU (slower)")

    check = sub.add_parser("check", parents=[common],
                           help="validate a scene and print its size and time step",
                           description="Load and voxelize SCENE without simulating it.")
    check.add_argument("scene", metavar="SCENE", help="scene YAML file")
    check.add_argument("--strict", action="store_true",
                       help="refuse a scene whose objects overlap (exit 2) instead of warning")

    render = sub.add_parser("render", parents=[common],
                            help="render a finished run again, without simulating",
                            description="Render RUN_DIR/particles/NNNNN.npz into "
                            "RUN_DIR/frames/NNNNN.png (and video.mp4) with RUN_DIR/scene.yaml.")
    render.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    render.add_argument("--spp", type=_frames, metavar="N",
                        help="samples per pixel (default: the scene's render.spp)")
    render.add_argument("--resolution", type=_pixels, nargs=2, metavar=("W", "H"),
                        help="picture size in pixels (default: the scene's render.resolution)")
    render.add_argument("--mode", choices=("path", "raster"), default=None,
                        help="path (path tracer) or raster (GGUI preview) (default: the "
                             "run's render.mode, path when that is none)")
    render.add_argument("--cluster", metavar="RAY", default=None,
                        help="render the frames as Ray tasks: ray (a local cluster, or the "
                             "one RAY_ADDRESS names) or ray://HOST:PORT (needs icemelt[cluster])")

    export = sub.add_parser("export", parents=[common],
                            help="write USD or VTK files of a finished run, without simulating",
                            description="Write RUN_DIR/run.usdc (usd) or RUN_DIR/particles.pvd "
                            "and vtk/NNNNN.vtp (vtk) from RUN_DIR/particles/NNNNN.npz and "
                            "RUN_DIR/scene.yaml.")
    export.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    export.add_argument("--format", type=_interop, required=True, metavar="FMT[,FMT]",
                        help="usd, vtk or both, comma-separated")

    view = sub.add_parser("view", parents=[common], help="watch a scene in an interactive window",
                          description="Simulate SCENE in a Taichi GGUI window: mouse orbits, "
                          "pans and zooms; keys: space pause, n step, r reset, c colour, "
                          "m surfaces, e emitters, arrows move the first emitter.")
    view.add_argument("scene", nargs="?", metavar="SCENE",
                      help=f"scene YAML file (default: the shipped {default_scene().name})")
    view.add_argument("--resolution", type=_pixels, nargs=2, metavar=("W", "H"),
                      default=None, help="window size in pixels (default: 1280 720)")
    view.add_argument("--offscreen", action="store_true",
                      help="no window: draw --frames N frames into --out DIR/view_NNNNN.png")
    view.add_argument("--frames", type=_frames, metavar="N", default=None,
                      help="with --offscreen: frames to simulate and draw (default: 10)")
    view.add_argument("--out", metavar="DIR", default=None,
                      help="with --offscreen: folder of the pictures (default: view/)")

    plot = sub.add_parser("plot", parents=[common], help="plot a run's log.jsonl",
                          description="Write PNG plots of RUN_DIR/log.jsonl against simulated "
                          "time into RUN_DIR/plots/: melted fraction, thermal energy, mean "
                          "temperature and particles per kind, wall time per stage; and "
                          "from particles/NNNNN.npz the air's temperature on a plane "
                          "through the ice (air_slice_NNNNN.png).")
    plot.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by icemelt run")
    plot.add_argument("--slice-frames", type=_frame_list, metavar="F[,F]", default=None,
                      help="frames of the air-temperature slices, the nearest particle file "
                      "to each (default: 4 spread over the run)")
    plot.add_argument("--slice-axis", choices=("x", "y", "z"), default="y",
                      help="the slice plane's normal (default: y, an x-z plane)")
    plot.add_argument("--slice-at", type=_float, metavar="VALUE", default=None,
                      help="the plane's position along --slice-axis in m (default: through "
                      "the centre of the ice)")

    bench = sub.add_parser("bench", parents=[common], help="print throughput figures",
                           description="Time the full solver step on dam-break tanks of "
                           "N water particles (see docs/performance.md).")
    bench.add_argument("--particles", type=_frames, nargs="+", metavar="N",
                       default=[100_000], help="water particles per case (default: 100000)")
    bench.add_argument("--steps", type=_frames, default=120, metavar="S",
                       help="timed steps per case; the figures are medians over them, with "
                            "the sorts amortised (default: 120)")
    bench.add_argument("--repeat", type=_frames, default=1, metavar="R",
                       help="times --steps, back to back, all in the medians (default: 1)")
    return parser
