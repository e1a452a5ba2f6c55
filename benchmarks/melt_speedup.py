"""Melt rate against heat.melt_speedup S: an ice cube in warm air (docs/model.md).

    python benchmarks/melt_speedup.py                  # the figures of docs/model.md
    python benchmarks/melt_speedup.py --speedups 2500 5000 10000 20000 --window 0.5 1.0
    python benchmarks/melt_speedup.py --spacing 0.0125 --speedups 5000 10000
    python benchmarks/melt_speedup.py --ice -5         # a cube that must warm first
    python benchmarks/melt_speedup.py --warm-from -10  # also: how fast cold ice warms

An ice cube (edge 0.1 m, at 0 degC or ``--ice``) is held in mid-air (not rigid) in a
closed box of air at 30 degC, and melted with latent heat L / S. The melted mass rate
is taken over the window (default 0.5 - 1 s, after the start-up transient of the
contact model):

    rate = (ice mass at t0 - ice mass at t1) / (t1 - t0)       (kg/s)

Only the ice's heat needs are divided by S; the air's side of the heat transfer is
physical, so once the ice is at 0 degC the rate should grow as S: the table gives the
rate, rate / S, and the ratio of each rate to the one before (2 per doubling of S).
At the largest S the cube has lost a large part of its mass by t1, its surface shrinks,
and the ratio falls below 2.

``--warm-from T`` adds a second table: the same cube starting at T degC (below 0) and
the rate its mean temperature rises over the first ``--warm-window`` seconds; with the
ice's heat capacity divided by S it should also grow as S (the air's flux into the ice
is the same, the ice's thermal mass S times smaller, and its diffusivity S times larger).
"""
import argparse
import sys
import time

from icemelt import runtime

EDGE, WIDTH, HEIGHT = 0.1, 0.25, 0.3


def cube_scene(spacing, speedup, t_ice, t_air):
    """The scene dict: the cube centred over the box's middle, 0.16 m above the floor."""
    return {
        "domain": {"lo": [0, 0, 0], "hi": [WIDTH, WIDTH, HEIGHT]}, "spacing": spacing,
        "air": {"enabled": True, "temperature": t_air},
        "heat": {"melt_speedup": speedup},
        "objects": [{"name": "cube", "kind": "ice", "temperature": t_ice,
                     "primitive": {"type": "box", "size": [EDGE] * 3},
                     "position": [WIDTH / 2, WIDTH / 2, 0.16]}],
    }



def melt_rate(spacing, speedup, window, t_ice, t_air):
    """Melted mass rate (kg/s) over ``window`` (t0, t1) (s), with what the table shows."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation

    sim = Simulation(scene_from_dict(cube_scene(spacing, speedup, t_ice, t_air)))
    m0 = sim.initial_ice_mass
    wall = time.perf_counter()
    ice = {}
    for t in window:
        sim.run_until(t)
        d = sim.diagnostics()
        ice[t] = m0 * (1.0 - d["melted_fraction"])
        T_ice = d["mean_temperature"]["ice"]
    t0, t1 = window
    return {"rate": (ice[t0] - ice[t1]) / (t1 - t0), "melted_t0": 1.0 - ice[t0] / m0,
            "T_ice_t1": T_ice if T_ice is not None else float("nan"),
            "melted_t1": 1.0 - ice[t1] / m0, "n": sim.n, "n_ice": sim.built.counts["ice"],
            "n_air": sim.built.counts["air"], "steps": sim.steps,
            "wall_s": time.perf_counter() - wall}


def warming_rate(spacing, speedup, duration, t_ice, t_air):
    """Mean ice temperature rise rate (K/s) over [0, duration] (s) of a cube at t_ice."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation

    sim = Simulation(scene_from_dict(cube_scene(spacing, speedup, t_ice, t_air)))
    T0 = sim.diagnostics()["mean_temperature"]["ice"]
    sim.run_until(duration)
    d = sim.diagnostics()
    return {"rate": (d["mean_temperature"]["ice"] - T0) / duration,
            "T1": d["mean_temperature"]["ice"], "melted": d["melted_fraction"], "n": sim.n,
            "steps": sim.steps}


def ratios(values):
    """Each value over the one before (nan for the first)."""
    return [float("nan")] + [b / a if a else float("nan") for a, b in zip(values, values[1:])]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", type=float, nargs="+", default=[2500, 5000, 10000, 20000])
    ap.add_argument("--spacing", type=float, default=0.025)
    ap.add_argument("--window", type=float, nargs=2, default=[0.5, 1.0], metavar=("T0", "T1"))
    ap.add_argument("--air", type=float, default=30.0, help="air temperature (degC)")
    ap.add_argument("--ice", type=float, default=0.0, help="the cube's initial temperature (degC)")
    ap.add_argument("--warm-from", type=float, default=None, metavar="T",
                    help="also time the warming of a cube starting at T degC (< 0)")
    ap.add_argument("--warm-window", type=float, default=0.01, help="warming window (s)")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    info = runtime.init(args.arch, threads=args.threads)
    t0, t1 = args.window
    print(f"ice cube {EDGE} m at {args.ice:g} degC held in air at {args.air} degC, spacing {args.spacing} m, "
          f"backend {info.arch}; melted mass rate over {t0:g} - {t1:g} s")
    print(f"{'S':>7} {'rate (g/s)':>10} {'rate/S (ug/s)':>13} {'x prev':>7} {'melted t0':>9} "
          f"{'melted t1':>9} {'T_ice t1':>8} {'particles':>9} {'ice':>5} {'air':>6} {'steps':>6} "
          f"{'wall s':>6}")
    rows = []
    for S in args.speedups:
        r = melt_rate(args.spacing, S, (t0, t1), args.ice, args.air)
        rows.append(r)
        ratio = ratios([x["rate"] for x in rows])[-1]
        print(f"{S:7.0f} {1e3 * r['rate']:10.3f} {1e9 * r['rate'] / S:13.3f} {ratio:7.3f} "
              f"{r['melted_t0']:9.3f} {r['melted_t1']:9.3f} {r['T_ice_t1']:8.3f} {r['n']:9d} {r['n_ice']:5d} "
              f"{r['n_air']:6d} {r['steps']:6d} {r['wall_s']:6.1f}")
        sys.stdout.flush()
    if args.warm_from is not None:
        print(f"\ncube starting at {args.warm_from:g} degC: mean ice temperature rise over "
              f"0 - {args.warm_window:g} s")
        print(f"{'S':>7} {'dT/dt (K/s)':>11} {'/S (mK/s)':>9} {'x prev':>7} {'T_ice end':>9} "
              f"{'melted':>7} {'particles':>9} {'steps':>6}")
        warm = []
        for S in args.speedups:
            r = warming_rate(args.spacing, S, args.warm_window, args.warm_from, args.air)
            warm.append(r)
            ratio = ratios([x["rate"] for x in warm])[-1]
            print(f"{S:7.0f} {r['rate']:11.3f} {1e3 * r['rate'] / S:9.4f} {ratio:7.3f} "
                  f"{r['T1']:9.3f} {r['melted']:7.4f} {r['n']:9d} {r['steps']:6d}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
