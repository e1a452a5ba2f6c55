"""Particle-steps per second of the full solver step, with per-stage milliseconds.

    python benchmarks/step_throughput.py --particles 50000 100000 250000 [--arch cpu]

Each case is a dam break: a water column filling the left 40% of a closed tank, at
spacing 0.01 m (h = 2 spacing, about 33 neighbours per particle). The first steps
(JIT compilation, first sort) are excluded; the timed steps are steps of the real
adaptive-dt loop, in `--repeat` windows of `--steps` steps of which the fastest is shown. Throughput counts moving (water) particles; wall particles are
reported separately because they are sorted and searched as well.
"""
import argparse
import json
import math
import os
import sys
import time

from icemelt import runtime
from icemelt.scene import scene_from_dict


def dam_break(n_water: int, spacing: float = 0.01) -> dict:
    # water block w x d x hgt with w = 0.4 L, d = 0.5 L, hgt = 0.5 L; tank L x d x 0.7 L
    vol = n_water * spacing ** 3
    L = (vol / (0.4 * 0.5 * 0.5)) ** (1.0 / 3.0)
    L = math.ceil(L / spacing / 10) * 10 * spacing
    return {
        "name": f"bench_{n_water}",
        "domain": {"lo": [0, 0, 0], "hi": [L, 0.5 * L, 0.7 * L]},
        "spacing": spacing,
        "water_blocks": [{"lo": [0, 0, 0], "hi": [0.4 * L, 0.5 * L, 0.5 * L]}],
        "time": {"fps": 1000},
    }


def run_case(n_water: int, steps: int, warmup: int, repeat: int = 3) -> dict:
    from icemelt.solver import Simulation

    loaded = scene_from_dict(dam_break(n_water), source=f"<bench {n_water}>")
    t0 = time.perf_counter()
    sim = Simulation(loaded)
    t_build = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    # best of `repeat` windows: this machine's other load only ever slows a window down
    best = None
    for _ in range(repeat):
        sim.timers.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        wall = time.perf_counter() - t0
        stages = sim.timers.reset()
        if best is None or wall < best[0]:
            best = (wall, stages)
    wall, stages = best
    counts = sim.built.counts
    n_moving = counts["water"] + counts["air"]
    return {
        "water": counts["water"], "wall": counts["wall"], "total": sim.n,
        "steps": steps, "seconds": wall, "build_s": t_build,
        "particle_steps_per_s": n_moving * steps / wall,
        "ms_per_step": 1e3 * wall / steps,
        "stage_ms": {k: 1e3 * v / steps for k, v in stages.items()},
        "neighbours_per_particle": sim.mean_neighbors(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[50_000, 100_000, 250_000])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3, help="timed windows per case; the best is shown")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    args = ap.parse_args(argv)
    info = runtime.init(args.arch, threads=args.threads)
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads, cpu_count {os.cpu_count()}")
    for n in args.particles:
        r = run_case(n, args.steps, args.warmup, args.repeat)
        if args.json:
            print(json.dumps(r))
            continue
        stages = "  ".join(f"{k} {v:.2f}" for k, v in r["stage_ms"].items())
        print(f"{r['water']:>8d} water + {r['wall']:>7d} wall: "
              f"{r['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
              f"{r['ms_per_step']:7.2f} ms/step, {r['neighbours_per_particle']:.1f} neighbours  "
              f"[{stages}] ms")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
