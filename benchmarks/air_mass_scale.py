"""What air.mass_scale changes: a warm parcel's acceleration, and the load of ice on a
support in air (docs/model.md, the table of settings).

    python benchmarks/air_mass_scale.py                          # both, mass_scale 100 and 1
    python benchmarks/air_mass_scale.py --cases parcel --mass-scales 100 10 1
    python benchmarks/air_mass_scale.py --cases support --mass-scales 100

``parcel``: a sphere of air at 60 degC (radius 3 spacings, 7.5 cm at s = 2.5 cm) in
the middle of a box of air at 20 degC, at rest. Air is mass_scale times heavier in its
own momentum equation, and its pressure and viscosity are too, so its accelerations
should be the physical ones whatever mass_scale is. Predicted: Archimedes with the
particles' masses (the ambient's pressure still hydrostatic, t < R / c0),
a = g (m_ambient / m_parcel - 1), which equals eq. (5)'s g theta dT / (1 + theta T_a);
measured: the parcel's mean vertical velocity over time after the first step and after
the second (the pressure starts to answer within it), and the slope over R / c0 to
3 R / c0, when the surrounding air must move with it (added mass; a sphere's
g (rho_a - rho_p) / (rho_p + rho_a / 2) is given beside it).

``support``: an ice cube (0.1 m, 4 x 4 x 4 particles, rigid) resting on a solid support
in still air at 0 degC, heat off. The mean contact force on the cube from 0.3 to 0.4 s
(``sim.rigid.contact_forces()``, N) against its weight from the geometry (64 particles
of rho_ice s^3 each). Water and ice feel air's pressure and drag at its physical
density (the pair force of air on them is divided by mass_scale), so the load should be
the weight, up to the physical air's gauge pressure on the top face (the support seals
the bottom), whatever mass_scale is; ``--no-air`` adds the same cube in vacuum.
"""
import argparse
import sys
import time

import numpy as np

from icemelt import runtime

G = 9.81
THETA = 1.0 / 273.15



def parcel(mass_scale, steps, spacing=0.025, T_p=60.0, T_a=20.0):
    """The parcel's predicted and measured accelerations (m/s^2) over ``steps`` steps."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_AIR

    W, H = 0.3, 0.4
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": spacing,
        "air": {"enabled": True, "temperature": T_a, "mass_scale": mass_scale},
        "objects": [{"name": "parcel", "kind": "air", "temperature": T_p,
                     "primitive": {"type": "sphere", "radius": 3 * spacing},
                     "position": [W / 2, W / 2, H / 2]}]}))
    p = sim.particles.to_numpy()
    inside, ambient = p["obj"] == 0, (p["kind"] == KIND_AIR) & (p["obj"] != 0)
    m_p, m_a = float(p["m"][inside].mean()), float(p["m"][ambient].mean())
    t, w = [], []
    wall = time.perf_counter()
    for _ in range(steps):
        sim.step()
        now = sim.particles.to_numpy()   # reordered by the neighbour sort: select anew
        t.append(sim.time)
        w.append(float(now["v"][now["obj"] == 0, 2].mean()))
    t, w = np.array(t), np.array(w)
    R_c0 = 3 * spacing / sim.params.sound_speed
    late = (t > R_c0) & (t < 3 * R_c0)
    return {
        "archimedes": G * (m_a / m_p - 1.0),
        "eq5": G * THETA * (T_p - T_a) / (1.0 + THETA * T_a),
        "first": w[0] / t[0], "two": w[1] / t[1],
        "late": float(np.polyfit(t[late], w[late], 1)[0]) if late.sum() > 1 else float("nan"),
        "added_mass": G * (m_a - m_p) / (m_p + 0.5 * m_a),
        "n": sim.n, "n_parcel": int(inside.sum()), "steps": sim.steps, "dt": float(t[0]),
        "c0": sim.params.sound_speed, "wall_s": time.perf_counter() - wall,
    }


def support(mass_scale, air=True, spacing=0.025, t_settle=0.3, t_end=0.4):
    """Mean contact force on the cube over [t_settle, t_end] (N) against its weight (N)."""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.core.state import KIND_ICE

    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.3, 0.3, 0.35]}, "spacing": spacing,
          "gravity": [0.0, 0.0, -G], "heat": {"enabled": False}, "rigid": {"enabled": True},
          "objects": [{"kind": "ice", "primitive": {"type": "box", "size": [0.1, 0.1, 0.1]},
                       "position": [0.15, 0.15, 0.15]},
                      {"kind": "solid", "primitive": {"type": "box", "size": [0.15, 0.15, 0.1]},
                       "position": [0.15, 0.15, 0.05]}]}
    if air:
        sc["air"] = {"enabled": True, "temperature": 0.0, "mass_scale": mass_scale}
    sim = Simulation(scene_from_dict(sc))
    wall = time.perf_counter()
    sim.run_until(t_settle)
    forces = []
    while sim.time < t_end - 1e-9:
        sim.step()
        forces.append(sim.rigid.contact_forces()[0])
    p = sim.particles.to_numpy()
    n_ice = int((p["kind"] == KIND_ICE).sum())
    weight = n_ice * float(sim.loaded.scene.materials.ice.density) * spacing ** 3 * G
    return {"F": float(np.mean(forces, axis=0)[2]), "weight": weight, "n": sim.n,
            "n_ice": n_ice, "n_air": sim.built.counts["air"], "steps": sim.steps,
            "wall_s": time.perf_counter() - wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["parcel", "support"], choices=["parcel", "support"])
    ap.add_argument("--mass-scales", type=float, nargs="+", default=[100.0, 1.0])
    ap.add_argument("--steps", type=int, default=25, help="parcel steps")
    ap.add_argument("--no-air", action="store_true", help="support: also the cube in vacuum")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    info = runtime.init(args.arch, threads=args.threads)
    print(f"backend {info.arch}")
    if "parcel" in args.cases:
        print("\nparcel: 60 degC air, R = 7.5 cm, in 20 degC air; accelerations (m/s^2)")
        print(f"{'mass_scale':>10} {'eq5':>7} {'predicted':>9} {'step 1':>7} {'steps 1-2':>9} "
              f"{'ratio':>6} {'late':>6} {'sphere':>6} {'dt (s)':>8} {'c0':>6} {'particles':>9} "
              f"{'parcel':>6} {'wall s':>6}")
        for ms in args.mass_scales:
            r = parcel(ms, args.steps)
            print(f"{ms:10g} {r['eq5']:7.4f} {r['archimedes']:9.4f} {r['first']:7.4f} "
                  f"{r['two']:9.4f} {r['two'] / r['archimedes']:6.4f} {r['late']:6.3f} "
                  f"{r['added_mass']:6.3f} {r['dt']:8.2e} {r['c0']:6.1f} {r['n']:9d} "
                  f"{r['n_parcel']:6d} {r['wall_s']:6.1f}")
            sys.stdout.flush()
    if "support" in args.cases:
        print("\nice cube (0.1 m, rigid) on a solid support in still air at 0 degC: mean "
              "contact force over 0.3 - 0.4 s")
        print(f"{'mass_scale':>10} {'F_z (N)':>8} {'weight':>8} {'F/weight':>9} {'particles':>9} "
              f"{'ice':>4} {'air':>6} {'steps':>6} {'wall s':>6}")
        cases = [(ms, True) for ms in args.mass_scales] + ([(1.0, False)] if args.no_air else [])
        for ms, air in cases:
            r = support(ms, air)
            label = f"{ms:g}" if air else "no air"
            print(f"{label:>10} {r['F']:8.4f} {r['weight']:8.4f} {r['F'] / r['weight']:9.5f} "
                  f"{r['n']:9d} {r['n_ice']:4d} {r['n_air']:6d} {r['steps']:6d} {r['wall_s']:6.1f}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
