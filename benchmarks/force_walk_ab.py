"""The force stage of this tree against another checkout's, inside the same real steps.

    python benchmarks/force_walk_ab.py OTHER_TREE [--scene S] [--frames F] [--steps N]

Runs the scene (default: the shipped default scene) for F frames (default 3) to reach a
developed state, then N more steps (default 240) in which the force stage (the force
walk with the heat pass inside it, ``WCSPH.forces``) alternates step by step between
this tree's kernel and the kernel of OTHER_TREE (its ``sph/wcsph.py``,
``thermal/heat.py`` and ``thermal/conduction.py``, loaded beside this tree's and built
on the same particles, grid and materials). Everything else in the steps is this
tree's. The two kernels see the same states and the same caches (each step's other
stages run in between), which separate runs on a shared machine do not give: its speed
drifts by 10-40 % over minutes.

Prints, for each tree, the median milliseconds of the force stage on the steps whose
air-air heat pairs wait and on those whose pairs run (``HeatSolver.air_share``), how
many of each the window held, and the 7 : 1 mix of the two (the default scene runs its
air-air pairs every 8 steps), with the particle count and the backend.

OTHER_TREE must be a checkout whose ``WCSPH`` takes ``(particles, grid, params,
materials, guard, heat=, conduct=)`` (every version since the heat pass moved into
the force walk).
"""
import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other checkout (its repository root)")
    ap.add_argument("--scene", default=str(REPO / "scenes" / "dinosaur.yaml"))
    ap.add_argument("--frames", type=int, default=3, help="frames run before the window")
    ap.add_argument("--steps", type=int, default=240, help="steps in the window")
    ap.add_argument("--arch", default="cpu")
    args = ap.parse_args(argv)

    import taichi as ti
    from icemelt import runtime
    from icemelt.core.state import KIND_AIR, KIND_WATER
    runtime.init(args.arch)
    from icemelt.scene.load import load_scene
    from icemelt.sim.solver import Simulation
    from icemelt.thermal.radiation import Radiation

    other = Path(args.other) / "icemelt"
    cond = _load("other_conduction", other / "thermal" / "conduction.py")
    heat_mod = _load("other_heat", other / "thermal" / "heat.py")
    heat_mod.HEAT_TERMS = (cond.Conduction, Radiation)
    wcsph = _load("other_wcsph", other / "sph" / "wcsph.py")

    sim = Simulation(load_scene(args.scene))
    for _ in range(args.frames):
        sim.advance_frame()
    h = sim.heat
    other_heat = heat_mod.HeatSolver(sim.particles, sim.grid, h.h, h.params, sim.materials,
                                     sim.guard)
    other_sph = wcsph.WCSPH(sim.particles, sim.grid, sim.params, sim.materials, sim.guard,
                            heat=other_heat, conduct=True)
    trees = [("this tree", sim.sph.forces), (str(args.other), other_sph.forces)]
    times = {name: ([], []) for name, _ in trees}
    current = [trees[0]]

    def timed(n, dt, air):
        name, forces = current[0]
        ti.sync()
        t0 = time.perf_counter()
        forces(n, dt, air)
        ti.sync()
        times[name][1 if air > 0 else 0].append(1e3 * (time.perf_counter() - t0))

    sim.stage_forces.fn = timed
    for k in range(4):   # both kernels compiled before the window
        current[0] = trees[k % 2]
        sim.step()
    times = {name: ([], []) for name, _ in trees}
    for k in range(args.steps):
        # the tree alternates every step, and once more every 8 steps, so that both get
        # steps whose air-air pairs run
        current[0] = trees[(k + k // 8) % 2]
        sim.step()
    kind = sim.particles.attrs.kind.to_numpy()
    moving = int(((kind == KIND_WATER) | (kind == KIND_AIR)).sum())
    print(f"{args.scene}: {sim.n} particles ({moving} moving), {args.arch}, "
          f"{args.steps} steps after {args.frames} frames")
    for name, (wait, run) in times.items():
        w = statistics.median(wait)
        r = statistics.median(run) if run else float("nan")
        print(f"  {name}: force stage {w:.2f} ms on {len(wait)} steps whose air-air pairs "
              f"wait, {r:.2f} ms on {len(run)} whose pairs run; 7:1 mix {(7 * w + r) / 8:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
