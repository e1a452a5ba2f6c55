"""Particle-steps per second of a peer: the WCSPH of SPH_Taichi (erizmr/SPH_Taichi) on
icemelt's dam break (docs/performance.md, "a plain Taichi WCSPH of the same Taichi version").

    python benchmarks/peer_wcsph.py --peer ~/src/SPH_Taichi --particles 97336
    python benchmarks/peer_wcsph.py --peer ~/src/SPH_Taichi --particles 97336 --settle 0.2
    python benchmarks/peer_wcsph.py --peer ~/src/SPH_Taichi --particles 20000 --steps 50 --json
    python benchmarks/step_throughput.py --particles 97336 --settle 0.2   # icemelt, beside it

``--peer`` is a checkout of https://github.com/erizmr/SPH_Taichi (nothing of it is
copied here; it needs ``trimesh`` and ``matplotlib`` importable, as its own
requirements say). Its modules are loaded from that folder by path; its
``run_simulation.py`` (a window, and its own ``ti.init``) is not used: Taichi is started
by ``icemelt.runtime.init`` (f32, as icemelt runs), the peer's ``ParticleSystem`` is
built from a scene file written here, and its solver's ``step()`` is timed. As shipped
the peer does not run on the CPU backend: its grid sort calls Taichi's
``PrefixSumExecutor``, which raises on anything but CUDA and Vulkan; there the script
swaps in its own serial prefix sum (:class:`SerialPrefixSum`; the header line says so).

The case is :func:`icemelt.app.bench.dam_break`: a cube of ``side = round(n^(1/3))``
particles a side at spacing s = 0.01 m in one corner of a tank 2.5 x 1 x 1.4 times the
cube, gravity -z. In the peer the spacing is its particle diameter (``particleRadius``
= s / 2) and its support radius 4 r = 2 s is icemelt's h = 2 spacings; its walls are a
clamp at ``padding`` = one support radius inside its domain, so the domain is the tank
grown by that on every side and the fluid block is offset by it (and by s / 2, where
icemelt puts its first particle). Its own parameters are kept: rho0 1000, stiffness
50 000, exponent 7 (c = 18.7 m/s), its viscosity and surface tension; its fixed time
step is ``--dt`` (default 2e-4 s: its shipped scenes' 4e-4 s at r = 0.01, scaled to
r = 0.005). It has no wall particles, so every particle counted moves.

Timing as :func:`icemelt.app.bench.run_case`: ``--warmup`` steps (JIT compilation), then
``--settle`` simulated seconds (0.2: the collapsed column, the developed flow), then the
the median over ``--steps`` steps, each ended by ``ti.sync()`` (the peer sorts
every step, so no step is unlike the others).
"""
import argparse
import contextlib
import importlib.util
import io
import statistics
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from icemelt import runtime

#: The peer's modules, in the order they import one another.
PEER_MODULES = ("config_builder", "scan_single_buffer", "sph_base", "WCSPH", "DFSPH",
                "particle_system")


def load_peer(root: Path):
    """The peer's ``particle_system`` module, loaded from ``root`` by path. Its modules
    import one another by bare name, so each is registered under that name."""
    for name in PEER_MODULES:
        path = root / f"{name}.py"
        if not path.is_file():
            raise SystemExit(f"{root}: no {name}.py; is this a checkout of erizmr/SPH_Taichi?")
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules["particle_system"]


def peer_commit(root: Path) -> str:
    """The checkout's commit, or 'unknown' (an exported tree has no .git)."""
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class SerialPrefixSum:
    """In-place inclusive prefix sum of an i32 field, for backends without Taichi's
    ``PrefixSumExecutor`` (CUDA and Vulkan only; the peer's cell counts go through it
    once a step). One serial loop over the cells: tens of microseconds at 10^5 cells."""

    def __init__(self):
        import taichi as ti

        @ti.kernel
        def scan(a: ti.template()):
            ti.loop_config(serialize=True)
            for i in range(1, a.shape[0]):
                a[i] += a[i - 1]

        self._scan = scan

    def run(self, counts):
        self._scan(counts)


def dam_break_config(n_water: int, spacing: float, dt: float) -> dict:
    """The peer's scene (its JSON layout) of :func:`icemelt.app.bench.dam_break` (n_water)."""
    side = max(4, round(n_water ** (1.0 / 3.0)))
    a = side * spacing
    pad = 2.0 * spacing   # the peer's padding: its support radius, 4 r = 2 s
    tank = (2.5 * a, a, 1.4 * a)
    start = pad + 0.5 * spacing
    return {
        "Configuration": {
            "domainStart": [0.0, 0.0, 0.0],   # the peer's walls assume 0 here
            "domainEnd": [t + 2.0 * pad for t in tank],
            "particleRadius": 0.5 * spacing,
            "numberOfStepsPerRenderUpdate": 1,
            "density0": 1000.0,
            "simulationMethod": 0,            # WCSPH
            "gravitation": [0.0, 0.0, -9.81],
            "timeStepSize": dt,
            "stiffness": 50000.0,
            "exponent": 7.0,
            "boundaryHandlingMethod": 0,
            "exportFrame": False, "exportPly": False, "exportObj": False,
        },
        # a block ends half a spacing short of side spacings, so that the peer's
        # np.arange lays exactly `side` particles along each axis
        "FluidBlocks": [{
            "objectId": 0, "start": [0.0, 0.0, 0.0], "end": [a - 0.5 * spacing] * 3,
            "translation": [start] * 3, "scale": [1, 1, 1], "velocity": [0.0, 0.0, 0.0],
            "density": 1000.0, "color": [50, 100, 200]}],
    }


def run_peer(ps_module, n_water, spacing, dt, steps, warmup, settle, serial_scan):
    """Time the peer's solver.step() on the dam break; what the table shows."""
    import taichi as ti

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dam_break.json"
        path.write_text(json.dumps(dam_break_config(n_water, spacing, dt)))
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):   # the peer prints its config
            cfg = ps_module.SimConfig(scene_file_path=str(path))   # its config_builder's
            ps = ps_module.ParticleSystem(cfg, GGUI=False)
            if serial_scan:
                ps.prefix_sum_executor = SerialPrefixSum()
            solver = ps.build_solver()
            solver.initialize()
    n = int(ps.particle_num[None])
    for _ in range(warmup):
        solver.step()
    ti.sync()
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    settle_steps = int(round(settle / dt))
    for _ in range(settle_steps):
        solver.step()
    ti.sync()
    t_settle = time.perf_counter() - t0
    step_s = []
    ti.sync()
    for _ in range(steps):
        t0 = time.perf_counter()
        solver.step()
        ti.sync()
        step_s.append(time.perf_counter() - t0)
    median = statistics.median(step_s)
    v = ps.v.to_numpy()[:n]
    return {"peer": "SPH_Taichi WCSPH", "particles": n, "expected": round(n_water ** (1 / 3)) ** 3,
            "steps": steps, "seconds": sum(step_s), "dt": dt,
            "particle_steps_per_s": n / median, "ms_per_step": 1e3 * median,
            "mean_ms": 1e3 * statistics.fmean(step_s),
            "build_s": t_build, "settle_s": settle, "settle_steps": settle_steps,
            "settle_wall_s": t_settle, "max_speed": float((v ** 2).sum(1).max() ** 0.5)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer", type=Path, required=True, help="a checkout of erizmr/SPH_Taichi")
    ap.add_argument("--particles", type=int, nargs="+", default=[97_336])
    ap.add_argument("--spacing", type=float, default=0.01)
    ap.add_argument("--dt", type=float, default=None, help="the peer's fixed step (s)")
    ap.add_argument("--steps", type=int, default=120, help="timed steps; the median is shown")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--settle", type=float, default=0.0, metavar="T",
                    help="simulated seconds before timing (0.2: the developed flow)")
    ap.add_argument("--arch", default="cpu", help="cpu, cuda, vulkan, metal, gpu or auto")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    args = ap.parse_args(argv)
    root = args.peer.expanduser().resolve()
    dt = args.dt if args.dt is not None else 4e-4 * args.spacing / 0.02
    info = runtime.init(args.arch, threads=args.threads)
    import taichi as ti

    ps_module = load_peer(root)
    serial_scan = info.arch not in ("cuda", "vulkan")
    print(f"peer SPH_Taichi WCSPH at {root} (commit {peer_commit(root)}), taichi "
          f"{'.'.join(map(str, ti.__version__))}, backend {info.arch}, "
          f"{info.threads or 'n/a'} CPU threads, cpu_count {os.cpu_count()}, dt {dt:g} s, "
          "cell prefix sum " + ("serial (ours)" if serial_scan else "the peer's own")
          + (f", after {args.settle:g} s of simulated time" if args.settle else ""))
    for n in args.particles:
        r = run_peer(ps_module, n, args.spacing, dt, args.steps, args.warmup, args.settle,
                     serial_scan)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"{r['particles']:>8d} water (icemelt's case: {r['expected']}): "
                  f"{r['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
                  f"{r['ms_per_step']:7.2f} ms/step, median of {r['steps']} steps (it sorts every "
                  f"step; mean {r['mean_ms']:.2f}); "
                  f"settle {r['settle_steps']} steps in {r['settle_wall_s']:.1f} s, "
                  f"max |v| {r['max_speed']:.2f} m/s, build + warmup {r['build_s']:.1f} s")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
