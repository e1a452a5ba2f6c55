"""Natural convection in air: a heater's plume and a rising warm parcel
(docs/validation.md, "Natural convection").

    python benchmarks/plume_and_parcel.py                   # both, as in docs/validation.md
    python benchmarks/plume_and_parcel.py --cases plume --t-end 0.8 --every 0.1
    python benchmarks/plume_and_parcel.py --cases parcel --t-end 0.5 --spacing 0.0125

``plume``: an emitter holds a 10 x 10 x 5 cm box of air (centre 0.175 m above the floor)
at 60 degC in a closed box of air at 30 degC (0.25 x 0.25 x 0.4 m), in mid-air. In the
column over the heater's footprint it prints the air's mean temperature above the room's
just above the heater (0.2 - 0.275 m) and just below it (0.075 - 0.15 m; by conduction
alone the two would be equal), the height of the centroid of the heat the air has
gained, m (T - T_room), above the heater's centre, how fast that centroid rises between
samples, and the mean vertical velocity of the air just above the heater.

``parcel``: a sphere of air at 60 degC (radius 3 spacings: 7.5 cm at s = 2.5 cm) in the
middle of a box of air at 20 degC (0.3 x 0.3 x 0.4 m), at rest. It prints the parcel
particles' mean rise since the start, that rise less the ambient air's (which settles a
little under its own weight), and their mean vertical velocity, now and the largest
over every step so far.
"""
import argparse
import sys
import time

import numpy as np

from icemelt import runtime


def plume(spacing, t_end, every, T_room=30.0, T_heater=60.0):
    """Rows of the plume's measures every ``every`` s up to ``t_end`` (s)."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_AIR

    W, H = 0.25, 0.4
    lo, hi = (0.075, 0.075, 0.15), (0.175, 0.175, 0.2)
    cx, cy, cz = (0.5 * (a + b) for a, b in zip(lo, hi))
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": spacing,
        "air": {"enabled": True, "temperature": T_room},
        "emitters": [{"region": {"type": "box", "lo": list(lo), "hi": list(hi)},
                      "temperature": T_heater, "relax_time": 0.05}]}))
    rows, z_prev, t_prev = [], None, 0.0
    wall = time.perf_counter()
    for k in range(1, int(round(t_end / every)) + 1):
        t = k * every
        sim.run_until(t)
        p = sim.particles.to_numpy()
        air, x = p["kind"] == KIND_AIR, p["x"]
        col = air & (np.abs(x[:, 0] - cx) < 0.05) & (np.abs(x[:, 1] - cy) < 0.05)
        above = col & (x[:, 2] > hi[2]) & (x[:, 2] < hi[2] + 0.075)
        below = col & (x[:, 2] > lo[2] - 0.075) & (x[:, 2] < lo[2])
        excess = p["m"][air].astype(np.float64) * (p["T"][air] - T_room)
        z_heat = float((excess * x[air, 2]).sum() / excess.sum()) - cz
        rows.append({
            "t": sim.time, "above": float(p["T"][above].mean() - T_room),
            "below": float(p["T"][below].mean() - T_room), "z_heat": z_heat,
            "rise": (z_heat - z_prev) / (sim.time - t_prev) if z_prev is not None else float("nan"),
            "w_above": float(p["v"][above, 2].mean())})
        z_prev, t_prev = z_heat, sim.time
    return rows, {"n": sim.n, "n_air": sim.built.counts["air"], "steps": sim.steps,
                  "wall_s": time.perf_counter() - wall}


def parcel(spacing, t_end, every, T_p=60.0, T_a=20.0):
    """Rows of the parcel's rise every ``every`` s up to ``t_end`` (s)."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_AIR

    W, H = 0.3, 0.4
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": spacing,
        "air": {"enabled": True, "temperature": T_a},
        "objects": [{"name": "parcel", "kind": "air", "temperature": T_p,
                     "primitive": {"type": "sphere", "radius": 3 * spacing},
                     "position": [W / 2, W / 2, H / 2]}]}))

    def heights(p):
        """Mean height (m) and vertical velocity (m/s) of the parcel; the ambient's height."""
        inside, ambient = p["obj"] == 0, (p["kind"] == KIND_AIR) & (p["obj"] != 0)
        return (float(p["x"][inside, 2].mean()), float(p["v"][inside, 2].mean()),
                float(p["x"][ambient, 2].mean()))

    z0, _, za0 = heights(sim.particles.to_numpy())
    rows, w_max = [], 0.0
    wall = time.perf_counter()
    for k in range(1, int(round(t_end / every)) + 1):
        t = k * every
        while sim.time < t - 1e-9:   # the fastest rise over every step, not only at t
            sim.step(min(sim.dt, t - sim.time))
            w_max = max(w_max, heights(sim.particles.to_numpy())[1])
        z, w, za = heights(sim.particles.to_numpy())
        rows.append({"t": sim.time, "rise": z - z0, "rel": (z - z0) - (za - za0), "w": w,
                     "w_max": w_max})
    n_parcel = int((sim.particles.to_numpy()["obj"] == 0).sum())
    return rows, {"n": sim.n, "n_parcel": n_parcel, "steps": sim.steps,
                  "wall_s": time.perf_counter() - wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["plume", "parcel"], choices=["plume", "parcel"])
    ap.add_argument("--spacing", type=float, default=0.025)
    ap.add_argument("--t-end", type=float, default=None,
                    help="simulated seconds (default: plume 0.8, parcel 0.5)")
    ap.add_argument("--every", type=float, default=0.1, help="print every this many seconds")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    info = runtime.init(args.arch, threads=args.threads)
    print(f"spacing {args.spacing} m, backend {info.arch}")
    if "plume" in args.cases:
        rows, r = plume(args.spacing, args.t_end or 0.8, args.every)
        print(f"\nplume: heater box 10 x 10 x 5 cm at 60 degC in 30 degC air; {r['n']} particles "
              f"({r['n_air']} air), {r['steps']} steps, {r['wall_s']:.1f} s wall")
        print(f"{'t (s)':>6} {'above (K)':>9} {'below (K)':>9} {'heat z (mm)':>11} "
              f"{'its rise (m/s)':>14} {'w above (m/s)':>13}")
        for row in rows:
            print(f"{row['t']:6.2f} {row['above']:9.3f} {row['below']:9.3f} {1e3 * row['z_heat']:11.1f} "
                  f"{row['rise']:14.3f} {row['w_above']:13.3f}")
        sys.stdout.flush()
    if "parcel" in args.cases:
        rows, r = parcel(args.spacing, args.t_end or 0.5, args.every)
        print(f"\nparcel: 60 degC air, R = {3 * args.spacing * 100:g} cm, in 20 degC air; "
              f"{r['n']} particles ({r['n_parcel']} in the parcel), {r['steps']} steps, "
              f"{r['wall_s']:.1f} s wall")
        print(f"{'t (s)':>6} {'rise (cm)':>9} {'vs ambient (cm)':>15} {'w (m/s)':>8} {'max w (m/s)':>11}")
        for row in rows:
            print(f"{row['t']:6.2f} {1e2 * row['rise']:9.2f} {1e2 * row['rel']:15.2f} "
                  f"{row['w']:8.3f} {row['w_max']:11.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
