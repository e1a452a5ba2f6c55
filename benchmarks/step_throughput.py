"""Particle-steps per second of the full solver step, with per-stage milliseconds.

    python benchmarks/step_throughput.py --particles 50000 100000 250000 [--arch cpu]
    python benchmarks/step_throughput.py --case melt --particles 100000 250000
    python benchmarks/step_throughput.py --particles 100000 --settle 0.2   # developed flow
    python benchmarks/step_throughput.py --arch cuda --particles 100000 1000000 --settle 0.2

The cases and the timing method are in :mod:`icemelt.app.bench` (also behind
``icemelt bench``): a dam break at spacing 0.01 m, h = 2 spacings; after ``--warmup``
steps one window of ``--steps`` consecutive steps (default 120) is timed step by
step, and the step time, the throughput and the per-stage milliseconds are medians
over the window (a line says so where fewer than 100 steps were timed). A second
line gives the neighbour sorts that ran inside the window (the skin scheme sorts
only when the lists may have gone stale) and says so when none did: the sort is
then in none of the figures. ``--json`` prints :func:`icemelt.app.bench.run_case`'s
dict (median_ms, mean_ms, steps_timed, sorts_in_window, stage_ms medians, ...).
"""
import argparse
import json
import os
import sys

from icemelt import runtime
from icemelt.app.bench import MIN_STEPS, format_case, run_case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[50_000, 100_000, 250_000])
    ap.add_argument("--steps", type=int, default=120,
                    help=f"timed steps, the medians are over them (default 120; fewer than "
                         f"{MIN_STEPS} are run, and flagged)")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--case", choices=["dam_break", "melt", "melt_rigid"], default="dam_break")
    ap.add_argument("--settle", type=float, default=0.0, metavar="T",
                    help="simulated seconds before timing (0.2: the dam break's developed flow)")
    ap.add_argument("--arch", default="cpu", help="cpu, cuda, vulkan, metal, gpu or auto")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true", help="print one JSON object per case")
    args = ap.parse_args(argv)
    info = runtime.init(args.arch, threads=args.threads)
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads, cpu_count {os.cpu_count()}"
          + (f", after {args.settle:g} s of simulated time" if args.settle else ""))
    for n in args.particles:
        r = run_case(n, args.steps, args.warmup, args.case, settle=args.settle)
        print(json.dumps(r) if args.json else format_case(r))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
