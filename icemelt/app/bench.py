"""Throughput measurement shared by ``icemelt bench`` and ``benchmarks/step_throughput.py``.

Cases, at spacing 0.01 m (h = 2 spacings, about 33 neighbours per bulk particle):
``dam_break``, a cube of water at one end of a closed tank (water SPH alone), and
``melt``, the full step with air: water, an ice cube and warm air filling a tank
(SPH + conduction between all kinds + air model + phase change), and ``melt_rigid``,
the same with the cube a rigid body (contacts, coupling, splitting checks). The first steps (JIT
compilation, first sort) are excluded; then one window of ``steps`` consecutive steps
of the real adaptive-dt loop is timed step by step, and the figures are medians over
its steps (at least :data:`MIN_STEPS` for a stable median; fewer are run but flagged):
the step time, the throughput from it and each stage's milliseconds. The step time
amortises the sorts: the medians of the steps that sorted and of the others, weighted
by their shares of the window. A median is a
typical step, which the other load of a shared machine moves less than a mean or a
best-of.

With the neighbour skin (:data:`icemelt.core.neighbors.NEIGHBOR_SKIN`) the particles are
sorted and the candidate lists collected only in some steps (when they may have gone
stale), so the window reports how many of its steps sorted
(``Simulation.refreshes``), the neighbour stage's median in those steps and in the
others, and the mean step beside the median; a window without a sort leaves the sort
out of every figure, and says so. Throughput counts moving (water and air) particles;
wall particles are sorted and searched too and are reported beside them.

``settle`` (s of simulated time) runs the case that long before timing: the dam
break after 0.2 s has collapsed into developed flow, the state peers time (a lattice
at rest is faster to search than particles in disorder, see docs/performance.md).
Stage timers synchronise the device (``Simulation(profile=True)``), and every timed
step ends with ``ti.sync()``, so the figures hold on a GPU too.
"""
import statistics
import time

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
import taichi as ti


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


#: Timed steps below which a median is flagged as resting on too few steps.
MIN_STEPS = 100


def run_case(n_water: int, steps: int, warmup: int, case: str = "dam_break",
             settle: float = 0.0) -> dict:
    """Time ``steps`` consecutive steps of ``case`` after ``warmup`` steps and ``settle``
    s of simulated time; the figures are medians over the steps (module docstring).

    Keys (times in ms unless named ``_s``): ``ms_per_step``, the typical step with the
    sorts amortised (the median of the steps that sorted and of those that did not,
    weighted by their shares of the window; with heat in air, likewise the steps whose
    air-air pairs ran, ``air_steps_in_window``, and those whose waited), ``median_ms`` (the plain median) and
    ``mean_ms`` of the step, ``steps_timed`` (also ``steps``), ``sorts_in_window``
    (steps that sorted the particles and collected the lists), ``stage_ms`` (median per
    stage) and ``stage_mean_ms``, ``neighbors_sort_ms`` / ``neighbors_other_ms`` (the
    neighbour stage's median in the steps with a sort and in the others, None where
    there were none), ``particle_steps_per_s`` (moving particles over ``ms_per_step``),
    ``seconds`` (the window's wall time), the particle counts, build and settle times.
    """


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
    step_s, sorted_step, air_step, stage_s = [], [], [], {}
    sim.timers.reset()
    ti.sync()
    refreshes0 = sim.refreshes
    t_window = time.perf_counter()
    for _ in range(steps):
        before = sim.refreshes
        t0 = time.perf_counter()
        sim.step()
        ti.sync()
        step_s.append(time.perf_counter() - t0)
        sorted_step.append(sim.refreshes != before)
        air_step.append(sim.air_share > 0.0)
        for name, sec in sim.timers.reset().items():
            stage_s.setdefault(name, []).append(sec)
    wall = time.perf_counter() - t_window
    sorts = sim.refreshes - refreshes0
    median_s = statistics.median(step_s) if step_s else float("nan")
    nbr = stage_s.get("neighbors", [])
    in_sort = [t for t, s in zip(nbr, sorted_step) if s]
    no_sort = [t for t, s in zip(nbr, sorted_step) if not s]
    # the typical step with the sorts amortised: a plain median leaves out the steps
    # that sort (a fifth or fewer of them), so it is the median of each kind of step
    # weighted by how often it came (kinds: sorted or not, air-air pairs run or not)
    kinds = {}
    for t, s, a in zip(step_s, sorted_step, air_step):
        kinds.setdefault((s, a), []).append(t)
    typical_s = (sum(len(v) * statistics.median(v) for v in kinds.values()) / len(step_s)
                 if step_s else median_s)
    counts = sim.built.counts
    n_moving = counts["water"] + counts["air"]
    return {
        "case": case, "water": counts["water"], "air": counts["air"], "ice": counts["ice"],
        "wall": counts["wall"], "total": sim.n,
        "steps": len(step_s), "steps_timed": len(step_s), "seconds": wall, "build_s": t_build,
        "settle_s": float(settle), "settle_steps": settle_steps, "settle_wall_s": t_settle,
        "time": float(sim.time),
        "particle_steps_per_s": n_moving / typical_s,
        "median_ms": 1e3 * median_s, "ms_per_step": 1e3 * typical_s,
        "mean_ms": 1e3 * statistics.fmean(step_s) if step_s else float("nan"),
        "sorts_in_window": int(sorts),
        "air_steps_in_window": int(sum(air_step)),
        "neighbor_skin": float(sim.grid.skin),
        "neighbors_sort_ms": 1e3 * statistics.median(in_sort) if in_sort else None,
        "neighbors_other_ms": 1e3 * statistics.median(no_sort) if no_sort else None,
        "stage_ms": {k: 1e3 * statistics.median(v) for k, v in stage_s.items()},
        "stage_mean_ms": {k: 1e3 * statistics.fmean(v) for k, v in stage_s.items()},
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
    """The figures of :func:`run_case`: a first line with the counts, particle-steps/s,
    the median ms/step, neighbours and the stages' median milliseconds; a second with
    the sorts in the window; a third where the median rests on fewer than
    :data:`MIN_STEPS` steps."""
    stages = "  ".join(f"{k} {v:.2f}" for k, v in r["stage_ms"].items())
    fluid = f"{r['water']:>8d} water"
    if r.get("air") or r.get("ice"):
        fluid += f" + {r['air']:>7d} air + {r['ice']:>6d} ice"
    n, sorts = r["steps_timed"], r["sorts_in_window"]
    lines = [f"{fluid} + {r['wall']:>7d} wall: "
             f"{r['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s, "
             f"{r['ms_per_step']:7.2f} ms/step (medians over {n} steps, sorts amortised; "
             f"plain median {r['median_ms']:.2f}, mean {r['mean_ms']:.2f}), "
             f"{r['neighbours_per_particle']:.1f} neighbours  [medians: {stages}] ms"]
    if sorts == 0:
        lines.append(f"  sorts in window: 0 of {n} steps (the lists were never rebuilt: "
                     f"the 'neighbors' stage is not represented)")
    else:
        other = r["neighbors_other_ms"]
        lines.append(f"  sorts in window: {sorts} of {n} steps; 'neighbors' median "
                     f"{r['neighbors_sort_ms']:.2f} ms in a step with a sort"
                     + (f", {other:.2f} ms in the others" if other is not None else ""))
    air = r.get("air_steps_in_window", n)
    if r.get("air") and air < n:
        lines.append(f"  air-air heat in window: {air} of {n} steps (the slower clock, "
                     f"docs/model.md; amortised like the sorts)")
    if n < MIN_STEPS:
        lines.append(f"  note: the median is over {n} steps, fewer than {MIN_STEPS}")
    return "\n".join(lines)
