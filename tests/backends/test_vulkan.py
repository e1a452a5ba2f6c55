"""The same kernels through SPIR-V: a small subset on Vulkan (Mesa lavapipe in CI).

Runs in a subprocess because switching Taichi's backend discards every field of the
test session. Skipped where no Vulkan device exists (a failure where
ICEMELT_REQUIRE_VULKAN=1, as CI sets it once it installed lavapipe).
"""
import json
import subprocess
import sys
import textwrap

import pytest

from optional import skip_unless_required

#: Every script starts Taichi on the backend named by its argument, or reports that
#: it cannot.
PROLOGUE = textwrap.dedent("""
    import json, sys
    import numpy as np
    from icemelt import runtime
    arch = sys.argv[1]
    try:
        runtime.init(arch)
    except runtime.BackendUnavailable as e:
        print(json.dumps({"unavailable": str(e)}))
        raise SystemExit(0)
""")

SCRIPT = PROLOGUE + textwrap.dedent("""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    from icemelt.geometry.voxelize import voxelize
    from icemelt.geometry.primitives import primitive_mesh
    from icemelt.scene.schema import Sphere
    sphere = voxelize(primitive_mesh(Sphere(type="sphere", radius=0.1)), 0.01, (-0.2, -0.2, -0.2))
    scene = {"domain": {"lo": [0, 0, 0], "hi": [0.16, 0.16, 0.3]}, "spacing": 0.02,
             "water_blocks": [{"lo": [0, 0, 0], "hi": [0.16, 0.16, 0.2]}],
             "sph": {"artificial_viscosity": 0.2}, "time": {"fps": 50}}
    sim = Simulation(scene_from_dict(scene))
    for _ in range(5):
        sim.advance_frame()
    p = sim.particles.to_numpy()
    w = p["kind"] == 0
    d = sim.diagnostics()
    print(json.dumps({"arch": runtime.current().arch, "n_sphere": int(len(sphere)),
                      "rho_mean": float(p["rho"][w].mean()), "z_mean": float(p["x"][w, 2].mean()),
                      "mass": d["total_mass"], "ke": d["kinetic_energy"], "steps": sim.steps}))
""")


#: Every stage at once: water, warm air (eq. 4-6), conduction and melting, and a rigid
#: ice cube resting on a solid support above the water; two frames (32 steps). What
#: changed over them, per kind, is compared, not totals the integrator keeps whatever
#: a stage does.
FULL_SCRIPT = PROLOGUE + textwrap.dedent("""
    from icemelt.scene import scene_from_dict
    from icemelt.sim.solver import Simulation
    scene = {"domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.24]}, "spacing": 0.02,
             "water_blocks": [{"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.08], "temperature": 20.0}],
             "objects": [{"name": "support", "kind": "solid", "temperature": 20.0,
                          "primitive": {"type": "box", "size": [0.08, 0.08, 0.12]},
                          "position": [0.1, 0.1, 0.06]},
                         {"kind": "ice", "temperature": -5.0,
                          "primitive": {"type": "box", "size": [0.08, 0.08, 0.08]},
                          "position": [0.1, 0.1, 0.165]}],
             "air": {"enabled": True, "temperature": 40.0, "buoyancy_sigma": 5.0},
             "heat": {"melt_speedup": 50000.0}, "rigid": {"enabled": True},
             "sph": {"artificial_viscosity": 0.2}, "time": {"fps": 100}}
    sim = Simulation(scene_from_dict(scene))
    p0, d0 = sim.particles.to_numpy(), sim.diagnostics()
    for _ in range(2):
        sim.advance_frame()
    p, d = sim.particles.to_numpy(), sim.diagnostics()
    out = {"arch": runtime.current().arch, "steps": sim.steps, "bodies": d["bodies"],
           "melted": d["melted_fraction"]}
    for k in ("air", "water", "ice"):
        out["dT_" + k] = d["mean_temperature"][k] - d0["mean_temperature"][k]
    for k, name in ((0, "water"), (1, "air")):
        a, b = p0["kind"] == k, p["kind"] == k
        out["dz_" + name] = float(p["x"][b, 2].mean() - p0["x"][a, 2].mean())
        out["v_" + name] = float(np.linalg.norm(p["v"][b], axis=1).mean())
    ice0 = p0["kind"] == 2
    out["dz_body"] = d["body_positions"][0][2] - float(p0["x"][ice0, 2].mean())
    out["F_z"] = float(sim.rigid.contact_forces()[0][2])
    out["weight"] = float(p["m"][p["body"] >= 0].sum()) * 9.81
    print(json.dumps(out))
""")


def _run(arch, tmp_path, script_text=SCRIPT):
    script = tmp_path / f"backend_{arch}.py"  # Taichi needs kernel source in a file
    script.write_text(script_text)
    r = subprocess.run([sys.executable, str(script), arch], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_vulkan_matches_cpu(tmp_path):
    vk = _run("vulkan", tmp_path)
    if "unavailable" in vk:
        skip_unless_required("vulkan", f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path)
    assert vk["arch"] == "vulkan"
    assert vk["n_sphere"] == cpu["n_sphere"]          # voxelizer: the same lattice points
    # 250 steps of a sloshing block: measured the same density and height to the
    # digit, kinetic energy to 3.4e-6
    assert vk["steps"] == cpu["steps"]
    assert vk["rho_mean"] == pytest.approx(cpu["rho_mean"], rel=1e-5)
    assert vk["z_mean"] == pytest.approx(cpu["z_mean"], abs=1e-6)   # metres
    assert vk["ke"] == pytest.approx(cpu["ke"], rel=5e-5)


def test_vulkan_full_step_matches_cpu(tmp_path):
    """Heat, air, melting and a rigid body on a solid compile and run through SPIR-V,
    and change the state as the CPU does (f32 on both; sums in other orders).

    Measured (lavapipe against x64): the melted fraction and the air's change of mean
    temperature agree to 2e-8 and 1.3e-7 relative, the water's and air's mean speeds
    to 8e-6, the contact force to 4.5e-6, the displacements to the digit. Before the
    mark pass stopped using an atomic inside its neighbour loop, the body on Vulkan
    fell through the support (-2.0 mm in 0.02 s, free fall; contact force 0)."""
    vk = _run("vulkan", tmp_path, FULL_SCRIPT)
    if "unavailable" in vk:
        skip_unless_required("vulkan", f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path, FULL_SCRIPT)
    assert vk["arch"] == "vulkan"
    assert vk["steps"] == cpu["steps"]
    assert vk["bodies"] == cpu["bodies"] == 1
    # the stages acted: melt, air cooled by the ice, the body held by the support
    assert cpu["melted"] > 0.1 and cpu["dT_air"] < -0.1 and cpu["dT_ice"] > 1.0
    for r in (cpu, vk):
        assert abs(r["dz_body"]) < 2e-4            # metres; free fall is 2.0e-3
        assert r["F_z"] == pytest.approx(r["weight"], rel=0.02)   # measured +1.0 %
    for key, rel in (("melted", 1e-6), ("dT_air", 1e-6), ("dT_ice", 1e-6),
                     ("dT_water", 1e-5), ("v_water", 1e-4), ("v_air", 1e-4),
                     ("dz_water", 1e-4), ("dz_air", 1e-4), ("dz_body", 1e-5), ("F_z", 5e-5)):
        assert vk[key] == pytest.approx(cpu[key], rel=rel), (key, vk[key], cpu[key])


#: The path tracer's tree and walks through SPIR-V: a 1 280-triangle ice sphere on the
#: reference scene's ground under its sun, closest hits against brute force, a small
#: picture against the CPU's.
TRACE_SCRIPT = PROLOGUE + textwrap.dedent("""
    import trimesh
    from icemelt.render.pathtracer import PathTracer, reference as ref
    from icemelt.scene.render_schema import Render
    ball = trimesh.creation.icosphere(3, radius=0.5)
    ball.apply_translation((0.0, 0.0, 0.501))
    pt = PathTracer(Render.model_validate(ref.render_settings("sphere", (32, 18), 8)),
                    bounds=((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0)))
    pt.set_meshes([(ball, "ice")])
    rng = np.random.default_rng(2)
    o = rng.normal(size=(400, 3))
    o = 2.0 * o / np.linalg.norm(o, axis=1, keepdims=True) + (0.0, 0.0, 0.5)
    d = rng.uniform(-0.45, 0.45, (400, 3)) + (0.0, 0.0, 0.5) - o
    ids, t = pt.bvh.closest_hits(o, d)
    ref_ids, _ = pt.bvh.closest_hits_brute(o, d)
    img = pt.render(8)
    print(json.dumps({"arch": runtime.current().arch, "wide": pt.bvh.n_wide,
                      "hits": int((ids >= 0).sum()), "same": int((ids == ref_ids).sum()),
                      "mean": float(img.mean()), "centre": float(img[6:12, 13:19].mean())}))
""")


def test_vulkan_path_tracer_matches_cpu(tmp_path):
    vk = _run("vulkan", tmp_path, TRACE_SCRIPT)
    if "unavailable" in vk:
        skip_unless_required("vulkan", f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path, TRACE_SCRIPT)
    assert vk["arch"] == "vulkan"
    assert vk["wide"] == cpu["wide"]                      # the same tree
    assert vk["hits"] >= 200 and vk["same"] == 400         # every ray as brute force
    # Measured: the same picture to float precision. Without the sphere the mean is
    # 0.7 % higher and the centre 0.24 % lower.
    assert vk["mean"] == pytest.approx(cpu["mean"], rel=2e-3)
    assert vk["centre"] == pytest.approx(cpu["centre"], rel=1e-3)
