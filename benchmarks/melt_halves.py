"""Melted fraction of the heater's half of the ice against the far half, for a run.

    python benchmarks/melt_halves.py out/dinosaur [--every 10] [--axis 0]

The ice is split by the plane through its initial centre normal to --axis (x: the
heater of scenes/dinosaur.yaml stands on the high-x side). Per particle file it prints
the melted fraction of each half (icemelt.io.melt.melted_halves) and their ratio, the
ratio of the rates since the frame --from (after the start-up transient), and how far
the largest body's centre of mass has shifted (melting moves it too): the halves are
measured where the ice is now, so only frames before the ice moves count.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from icemelt.io.melt import melted_halves
from icemelt.io.slices import particle_frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--every", type=int, default=10, help="print every N-th frame")
    ap.add_argument("--axis", type=int, default=0)
    ap.add_argument("--from", dest="start", type=int, default=6,
                    help="frame the rate ratio is measured from (default 6, 0.2 s)")
    ap.add_argument("--obj", type=int, default=0, help="scene object index of the ice")
    args = ap.parse_args()
    root = Path(args.run_dir)
    moved = {}
    for line in (root / "log.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r.get("body_positions"):
            moved[r["frame"]] = np.asarray(r["body_positions"][0])
    c0 = moved.get(min(moved)) if moved else None
    base = None
    print(f"{'frame':>5} {'t (s)':>6} {'low':>6} {'high':>6} {'high/low':>8} "
          f"{'rate ratio':>10} {'CoM shift (mm)':>14}")
    for f in particle_frames(root):
        if f % args.every and f != args.start:
            continue
        r = melted_halves(root, f, axis=args.axis, obj=args.obj)
        if f == args.start:
            base = r
        rate = ((r["high"] - base["high"]) / (r["low"] - base["low"])
                if base is not None and f > args.start and r["low"] > base["low"] else float("nan"))
        d = (1e3 * float(np.linalg.norm(moved[f] - c0)) if c0 is not None and f in moved
             else float("nan"))
        t = float(np.load(root / "particles" / f"{f:05d}.npz")["time"])
        print(f"{f:5d} {t:6.2f} {r['low']:6.3f} {r['high']:6.3f} {r['high'] / max(r['low'], 1e-9):8.2f} "
              f"{rate:10.2f} {d:14.1f}")


if __name__ == "__main__":
    main()
