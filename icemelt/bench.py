"""Throughput measurement shared by ``icemelt bench`` and ``benchmarks/step_throughput.py``.

Cases, at spacing 0.01 m (h = 2 spacings, about 33 neighbours per bulk particle):
``dam_break``, a cube of water at one end of a closed tank (water SPH alone), and
``melt``, the full step with air: water, an ice cube and warm air filling a tank
(SPH + conduction between all kinds + air model + phase change), and ``melt_rigid``,
the same with the cube a rigid body (contacts, coupling, splitting checks). The first steps (JIT
compilation, first sort) are excluded; timed steps are steps of the real adaptive-dt
loop, in ``repeat`` windows of ``steps`` steps of which the fastest is kept (other
load on the machine only ever slows a window down). Throughput counts moving
(water and air) particles; wall particles are sorted and searched too and are
reported beside them.

``settle`` (s of simulated time) runs the case that long before timing: the dam
break after 0.2 s has collapsed into developed flow, the state peers time (a lattice
at rest is faster to search than particles in disorder, see docs/performance.md).
Stage timers synchronise the device (``Simulation(profile=True)``), and every window
ends with ``ti.sync()``, so the figures hold on a GPU too.
"""
import time

from icemelt.scene import scene_from_dict


def dam_break(n_water: int, spacing: float = 0.01) -> dict:
    """A cube of about ``n_water`` particles at one end of a tank 2.5 x 1 x 1.4 its size."""
    side = max(4, round(n_water ** (1.0 / 3.0)))
    a = side * spacing
    return {
        "name": f"bench_{n_water}",
        "domain": {"lo": [0, 0, 0], "hi": [2.5 * a, a, 1.4 * a]},
        "spacing": spacing,
        "water_blocks": [{"lo": [0, 0, 0], "hi": [a, a, a]}],
        "heat": {"enabled": False},
        "time": {"fps": 1000},
    }


def melt(n_particles: int, spacing: float = 0.01) -> dict:
    """About ``n_particles`` of water, ice and air: a tank a x a x 0.6 a, its bottom
    third water at 20 degC, an ice cube of a/4 on it, warm air (30 degC) above."""
    a = max(8, round((n_particles / 0.6) ** (1.0 / 3.0))) * spacing
    q = round(a / 4 / (2 * spacing)) * 2 * spacing  # cube edge, whole number of pairs
    return {
        "name": f"bench_melt_{n_particles}",
        "domain": {"lo": [0, 0, 0], "hi": [a, a, 0.6 * a]},
        "spacing": spacing,
        "heat": {"melt_speedup": 100.0},
        "air": {"enabled": True, "temperature": 30.0},
        "water_blocks": [{"lo": [0, 0, 0], "hi": [a, a, 0.2 * a], "temperature": 20.0}],
        "objects": [{"kind": "ice", "temperature": -5.0,
                     "primitive": {"type": "box", "size": [q, q, q]},
                     "position": [a / 2, a / 2, 0.2 * a + q / 2]}],
        "time": {"fps": 1000},
    }


def melt_rigid(n_particles: int, spacing: float = 0.01) -> dict:
    """:func:`melt` with the ice cube a rigid body, floating and melting on the water."""
    sc = melt(n_particles, spacing)
    sc["name"] = f"bench_melt_rigid_{n_particles}"
    sc["rigid"] = {"enabled": True}
    return sc


CASES = {"dam_break": dam_break, "melt": melt, "melt_rigid": melt_rigid}


def run_case(n_water: int, steps: int, warmup: int, repeat: int = 3, case: str = "dam_break",
             settle: float = 0.0) -> dict:
    import taichi as ti

    from icemelt.solver import Simulation

    loaded = scene_from_dict(CASES[case](n_water), source=f"<bench {case} {n_water}>")
    t0 = time.perf_counter()
    sim = Simulation(loaded, profile=True)
    t_build = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    t0 = time.perf_counter()
    settle_steps = 0
    while sim.time < settle:
        sim.step()
        settle_steps += 1
    t_settle = time.perf_counter() - t0
    # best of `repeat` windows: this machine's other load only ever slows a window down
    best = None
    for _ in range(repeat):
        sim.timers.reset()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        ti.sync()
        wall = time.perf_counter() - t0
        stages = sim.timers.reset()
        if best is None or wall < best[0]:
            best = (wall, stages)
    wall, stages = best
    counts = sim.built.counts
    n_moving = counts["water"] + counts["air"]
    return {
        "case": case, "water": counts["water"], "air": counts["air"], "ice": counts["ice"],
        "wall": counts["wall"], "total": sim.n,
        "steps": steps, "seconds": wall, "build_s": t_build,
        "settle_s": float(settle), "settle_steps": settle_steps, "settle_wall_s": t_settle,
        "time": float(sim.time),
        "particle_steps_per_s": n_moving * steps / wall,
        "ms_per_step": 1e3 * wall / steps,
        "stage_ms": {k: 1e3 * v / steps for k, v in stages.items()},
        "neighbours_per_particle": sim.mean_neighbors(),
    }


def time_ms(fn, repeats: int) -> tuple:
    """Run fn ``repeats`` times; (last result, mean wall time in ms)."""
    t0 = time.perf_counter()
    out = None
    for _ in range(repeats):
        out = fn()
    return out, (time.perf_counter() - t0) * 1e3 / repeats


def format_case(r: dict) -> str:
    """One line: counts, particle-steps/s, ms/step, neighbours, stage milliseconds."""
    stages = "  ".join(f"{k} {v:.2f}" for k, v in r["stage_ms"].items())
    fluid = f"{r['water']:>8d} water"
    if r.get("air") or r.get("ice"):
        fluid += f" + {r['air']:>7d} air + {r['ice']:>6d} ice"
    return (f"{fluid} + {r['wall']:>7d} wall: "
            f"{r['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
            f"{r['ms_per_step']:7.2f} ms/step, {r['neighbours_per_particle']:.1f} neighbours  "
            f"[{stages}] ms")
