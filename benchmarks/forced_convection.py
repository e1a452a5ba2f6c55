"""Forced convection: an ice sphere in a warm air stream against Ranz & Marshall 1952.

    python benchmarks/forced_convection.py                       # the table of docs/validation.md
    python benchmarks/forced_convection.py --spacing 0.02 0.0125 0.01   # with the finest
    python benchmarks/forced_convection.py --spacing 0.02 --speeds 0.5 --cases forced

The stream is made Galilean: a rigid ice sphere (``rigid.enabled``) is launched at
speed U through still air in zero gravity, so in the sphere's frame the air arrives
uniformly at U. (An emitter's push cannot make a uniform stream in the closed box: a
push over the whole cross-section has nowhere to send the air, and a partial one makes
a jet with its return flow.) The sphere, at 0 degC, only takes latent heat;
``heat.melt_speedup`` S divides it, so the sphere melts within a second while it
shrinks by less than ~20 %. The heat transfer coefficient is measured over a window
after the start transient,

    h = (melted mass L / S) / (A dT dt),

A = pi D_eq^2 of the unmelted volume (mean over the window), dT the ambient air's
temperature above 0 degC, and compared with h_RM = k / D (2 + 0.6 Re^(1/2) Pr^(1/3)),
Re = U D / nu, with the air's physical nu and Pr at the film temperature
(REFERENCES.md). Also given: h_RM with the simulation's effective viscosity (physical
plus the artificial term alpha c0 s / 10, docs/model.md), which is the Reynolds
number the particles actually flow at.

Cases (``--cases``): ``forced`` (U from ``--speeds``), ``still`` (U = 0, the same
scene: conduction into air that only moves if the sphere's cooling moves it, none in
zero gravity; measured over every speed's window), ``frozen`` (``sph.frozen`` with the
sphere launched at the largest U: nothing moves, heat only: the forced case with the
motion switched off). ``h_cond`` is the exact transient conduction into still air
over the same window, k (1/R + 1/sqrt(pi alpha t)) averaged (Carslaw & Jaeger 1959,
section 9.10): the reference of the still and frozen rows, and what the forced rows
add convection to (Ranz-Marshall's 2 is its t -> infinity limit).

The window is in units of D/U: it starts at ``--t0`` D/U and lasts ``--window`` D/U
(the still and frozen cases use the window of the largest speed). The box is long
enough for the sphere's travel plus one diameter of clearance at each end.
"""
import argparse
import math
import sys
import time

import numpy as np

from icemelt import runtime

#: Air at the film temperature 15 degC (REFERENCES.md: mu 1.7e-5 Pa s, c 1005, k 0.0243,
#: rho 1.293 at 0 degC, eq. 5 for the film's density)
MU_AIR, C_AIR, K_AIR, RHO_AIR0 = 1.7e-5, 1005.0, 0.0243, 1.293
RHO_ICE, LATENT = 916.7, 334000.0


def ranz_marshall(U, D, nu, pr, k=K_AIR):
    """h (W/(m^2 K)) of a sphere of diameter D (m) in a stream U (m/s)."""
    re = U * D / nu
    return k / D * (2.0 + 0.6 * math.sqrt(re) * pr ** (1.0 / 3.0)), re


def scene(spacing, U, D, t_end, T_air, speedup, frozen, width):
    """The scene dict: a box of cross-section width^2, the sphere one D from the -x end."""
    length = 2.5 * D + U * t_end + D
    c = [1.0 * D, width / 2, width / 2]
    return {
        "domain": {"lo": [0, 0, 0], "hi": [length, width, width]}, "spacing": spacing,
        "gravity": [0, 0, 0],
        "sph": {"frozen": bool(frozen)},
        "air": {"enabled": True, "temperature": T_air},
        "heat": {"melt_speedup": speedup},
        "rigid": {"enabled": not frozen},
        "objects": [{"name": "sphere", "kind": "ice", "temperature": 0.0,
                     "primitive": {"type": "sphere", "radius": D / 2}, "position": c,
                     "velocity": [U, 0.0, 0.0]}],
    }


def run(spacing, U, D, windows, T_air, speedup, frozen, width):
    """Measured h (W/(m^2 K)) over each window (t0, t1) (s), with what the table shows."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_ICE

    t_end = max(t1 for _, t1 in windows)
    sim = Simulation(scene_from_dict(scene(spacing, U, D, t_end, T_air, speedup, frozen, width)))
    m_ice0 = sim.initial_ice_mass
    wall = time.perf_counter()
    ice, x_ice = {0.0: m_ice0}, {}
    times = sorted({t for w in windows for t in w} | {t_end * k / 8 for k in range(1, 9)})
    for t in times:
        sim.run_until(t)
        ice[t] = m_ice0 * (1.0 - sim.diagnostics()["melted_fraction"])
        p = sim.particles.to_numpy()
        x_ice[t] = float(p["x"][p["kind"] == KIND_ICE, 0].mean())
    latent = LATENT / speedup
    rows = []
    for t0, t1 in windows:
        ts = [t for t in sorted(ice) if t0 - 1e-12 <= t <= t1 + 1e-12]
        d_eq = [(6.0 * ice[t] / (RHO_ICE * math.pi)) ** (1.0 / 3.0) for t in ts]
        area = float(np.trapezoid([math.pi * d * d for d in d_eq], ts) / (t1 - t0))
        h = (ice[t0] - ice[t1]) * latent / (area * T_air * (t1 - t0))
        speed = (x_ice[t1] - x_ice[t0]) / (t1 - t0) if not frozen else 0.0
        rows.append({"h": h, "speed": speed, "t0": t0, "t1": t1, "d_eq": d_eq[0]})
    return {"rows": rows, "n": sim.n, "n_air": sim.built.counts["air"],
            "n_ice": sim.built.counts["ice"], "shrink": 1.0 - ice[times[-1]] / m_ice0,
            "c0": sim.params.sound_speed, "steps": sim.steps,
            "wall_s": time.perf_counter() - wall}


def conduction(t0, t1, D, alpha, k=K_AIR):
    """Mean h (W/(m^2 K)) over [t0, t1] of a sphere at a fixed temperature suddenly put
    in still air: q = k dT (1/R + 1/sqrt(pi alpha t)) (Carslaw & Jaeger 1959, 9.10)."""
    return k * (2.0 / D + 2.0 * (math.sqrt(t1) - math.sqrt(t0)) / ((t1 - t0) * math.sqrt(math.pi * alpha)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, nargs="+", default=[0.02, 0.0125])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.25, 0.5])
    ap.add_argument("--cases", nargs="+", default=["forced", "still", "frozen"],
                    choices=["forced", "still", "frozen"])
    ap.add_argument("--diameter", type=float, default=0.1)
    ap.add_argument("--width", type=float, default=0.3, help="box cross-section (m)")
    ap.add_argument("--air", type=float, default=30.0, help="air temperature (degC)")
    ap.add_argument("--speedup", type=float, default=2000.0, help="heat.melt_speedup")
    ap.add_argument("--t0", type=float, default=1.0, help="window start (D/U)")
    ap.add_argument("--window", type=float, default=3.0, help="window length (D/U)")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    runtime.init(args.arch, threads=args.threads)
    D, T_air = args.diameter, args.air
    t_film = 0.5 * T_air
    rho_film = RHO_AIR0 / (1.0 + t_film / 273.15)
    nu, pr = MU_AIR / rho_film, MU_AIR * C_AIR / K_AIR
    alpha_art = 0.02   # sph.artificial_viscosity default
    u_top = max(args.speeds)
    print(f"sphere D = {D} m at 0 degC in air at {T_air} degC, zero gravity, melt_speedup "
          f"{args.speedup:g}; nu = {nu:.3g} m^2/s, Pr = {pr:.3f}; window [{args.t0}, "
          f"{args.t0 + args.window}] D/U")
    alpha = K_AIR / (rho_film * C_AIR)
    head = (f"{'case':7} {'s (m)':>7} {'U (m/s)':>7} {'Re':>6} {'window (s)':>11} {'h':>6} "
            f"{'h_RM':>6} {'ratio':>6} {'h_RMeff':>7} {'ratio':>6} {'h_cond':>6} {'U_sph':>6} "
            f"{'shrink':>6} {'D/s':>5} {'particles':>9} {'air':>6} {'ice':>5} {'steps':>6} {'wall s':>6}")
    print(head)
    for s in args.spacing:
        for case in args.cases:
            speeds = args.speeds if case == "forced" else [u_top]
            launch_speeds = speeds if case != "still" else [0.0]
            for U in launch_speeds:
                # forced: its own window; still: every speed's window; frozen: the top speed's
                window_speeds = {"forced": [U], "still": args.speeds, "frozen": [u_top]}[case]
                wins = [(args.t0 * D / u, (args.t0 + args.window) * D / u) for u in window_speeds]
                r = run(s, U, D, wins, T_air, args.speedup, case == "frozen", args.width)
                for row, (t0, t1) in zip(r["rows"], wins):
                    h_rm, re = ranz_marshall(U, D, nu, pr)
                    nu_eff = nu + alpha_art * r["c0"] * s / 10.0
                    h_eff, _ = ranz_marshall(U, D, nu_eff, nu_eff / alpha)
                    h_c = conduction(t0, t1, D, alpha)
                    print(f"{case:7} {s:7.4f} {U:7.3f} {re:6.0f} {t0:5.2f}-{t1:<5.2f} {row['h']:6.2f} "
                          f"{h_rm:6.2f} {row['h'] / h_rm:6.3f} {h_eff:7.2f} {row['h'] / h_eff:6.3f} "
                          f"{h_c:6.2f} {row['speed']:6.3f} {r['shrink']:6.3f} {D / s:5.1f} "
                          f"{r['n']:9d} {r['n_air']:6d} {r['n_ice']:5d} {r['steps']:6d} {r['wall_s']:6.1f}")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
