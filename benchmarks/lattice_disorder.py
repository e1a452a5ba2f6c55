"""Why a step gets slower as a run goes on: the same particles, on the lattice and off it.

    python benchmarks/lattice_disorder.py [--scene scenes/dinosaur.yaml] [--arch cpu]
    python benchmarks/lattice_disorder.py --checkpoint RUN/checkpoint.npz   # also a run's state

Builds the scene, then times the density and force passes and a sort with the
candidate walk (ms per call, best of ``--repeat`` windows) with the fluid particles
exactly on the lattice, as a scene starts, and again after moving each fluid particle
by a random offset of 1e-6, 1e-3, 0.05 and 0.3 spacings, and with ``--checkpoint`` in
the state a run of the same scene saved. The neighbour sets and the candidate cells
walked are the same for the smallest offset, so any difference is the cost of
disorder itself (data-dependent branches on which neighbours are inside h).
"""
import argparse
import time

import numpy as np

from icemelt import runtime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/dinosaur.yaml")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--calls", type=int, default=10)
    ap.add_argument("--checkpoint", default=None, help="a run's checkpoint.npz of this scene")
    args = ap.parse_args(argv)
    info = runtime.init(args.arch)
    import taichi as ti

    from icemelt.scene import load_scene
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_AIR, KIND_WATER

    sim = Simulation(load_scene(args.scene), profile=True)
    n, P = sim.n, sim.particles

    def best_ms(fn):
        fn()
        best = float("inf")
        for _ in range(args.repeat):
            ti.sync()
            t0 = time.perf_counter()
            for _ in range(args.calls):
                fn()
            ti.sync()
            best = min(best, (time.perf_counter() - t0) / args.calls * 1e3)
        return best

    state0 = sim.state_dict()
    x0 = state0["x"]
    kind = state0["kind"]
    fluid = (kind == KIND_WATER) | (kind == KIND_AIR)
    rng = np.random.default_rng(0)
    s = sim.params.spacing
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads; {args.scene}: {n} particles "
          f"({int(fluid.sum())} water and air)")
    def measure(label):
        def refresh():
            sim.refresh_due = True
            sim._neighbors()

        r = best_ms(refresh)
        d = best_ms(lambda: sim.sph.density_pressure(n))
        f = best_ms(lambda: sim.sph.forces(n))
        moving = (P.attrs.kind.to_numpy() == KIND_WATER) | (P.attrs.kind.to_numpy() == KIND_AIR)
        nb = sim.grid.nbr_count.to_numpy()[moving].mean()
        print(f"{label}: density {d:6.2f} ms  forces {f:6.2f} ms  sort + candidates {r:6.2f} ms  "
              f"({nb:.1f} neighbours)", flush=True)

    for amp in (0.0, 1e-6, 1e-3, 0.05, 0.3):
        x = x0.copy()
        x[fluid] += (rng.standard_normal((int(fluid.sum()), 3)) * amp * s).astype(np.float32)
        sim.load_state_dict({**state0, "x": x})
        measure(f"offset {amp:>7g} spacings")
    if args.checkpoint:
        sim.load_state_dict(dict(np.load(args.checkpoint)))
        measure(f"{args.checkpoint} (frame {sim.frame})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
