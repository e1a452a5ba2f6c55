"""Particle-steps per second of the full solver step, with per-stage milliseconds.

    python benchmarks/step_throughput.py --particles 50000 100000 250000 [--arch cpu]
    python benchmarks/step_throughput.py --case melt --particles 100000 250000
    python benchmarks/step_throughput.py --particles 100000 --settle 0.2   # developed flow
    python benchmarks/step_throughput.py --arch cuda --particles 100000 1000000 --settle 0.2

The cases and the timing method are in :mod:`icemelt.bench` (also behind
``icemelt bench``): a dam break at spacing 0.01 m, h = 2 spacings, best of
``--repeat`` windows of ``--steps`` steps after ``--warmup`` steps.
"""
import argparse
import json
import os
import sys

from icemelt import runtime
from icemelt.bench import format_case, run_case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[50_000, 100_000, 250_000])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3, help="timed windows per case; the best is shown")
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
        r = run_case(n, args.steps, args.warmup, args.repeat, args.case, settle=args.settle)
        print(json.dumps(r) if args.json else format_case(r))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
