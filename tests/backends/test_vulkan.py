"""The same kernels through SPIR-V: a small subset on Vulkan (Mesa lavapipe in CI).

Runs in a subprocess because switching Taichi's backend discards every field of the
test session. Skipped where no Vulkan device exists.
"""
import json
import subprocess
import sys
import textwrap

import pytest

#: Every script starts Taichi on the backend named by its argument, or reports that
#: it cannot.
PROLOGUE = textwrap.dedent("""
    import json, sys
    import numpy as np
    from icemelt import runtime
    arch = sys.argv[1]
    try:
        runtime.init(arch)
    except Exception as e:
        print(json.dumps({"unavailable": str(e)}))
        raise SystemExit(0)
""")

SCRIPT = PROLOGUE + textwrap.dedent("""
    from icemelt.scene import scene_from_dict
    from icemelt.solver import Simulation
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
#: ice cube resting on the water; a few steps.
FULL_SCRIPT = PROLOGUE + textwrap.dedent("""
    from icemelt.scene import scene_from_dict
    from icemelt.solver import Simulation
    scene = {"domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.24]}, "spacing": 0.02,
             "water_blocks": [{"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.08], "temperature": 20.0}],
             "objects": [{"kind": "ice", "temperature": 0.0,
                          "primitive": {"type": "box", "size": [0.08, 0.08, 0.08]},
                          "position": [0.1, 0.1, 0.13]}],
             "air": {"enabled": True, "temperature": 40.0, "buoyancy_sigma": 5.0},
             "heat": {"melt_speedup": 50000.0}, "rigid": {"enabled": True},
             "sph": {"artificial_viscosity": 0.2}, "time": {"fps": 100}}
    sim = Simulation(scene_from_dict(scene))
    for _ in range(2):
        sim.advance_frame()
    d = sim.diagnostics()
    p = sim.particles.to_numpy()
    ice = p["kind"] == 2
    print(json.dumps({"arch": runtime.current().arch, "steps": sim.steps, "mass": d["total_mass"],
                      "melted": d["melted_fraction"], "t_air": d["mean_temperature"]["air"],
                      "t_water": d["mean_temperature"]["water"], "bodies": d["bodies"],
                      "body_z": d["body_positions"][0][2], "z_ice": float(p["x"][ice, 2].mean()),
                      "thermal": d["thermal_energy"]}))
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
        pytest.skip(f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path)
    assert vk["arch"] == "vulkan"
    assert vk["n_sphere"] == cpu["n_sphere"]          # voxelizer: the same lattice points
    assert vk["mass"] == pytest.approx(cpu["mass"], rel=1e-6)
    assert vk["rho_mean"] == pytest.approx(cpu["rho_mean"], rel=1e-3)
    assert vk["z_mean"] == pytest.approx(cpu["z_mean"], abs=1e-3)   # metres
    assert abs(vk["steps"] - cpu["steps"]) <= 2


def test_vulkan_full_step_matches_cpu(tmp_path):
    """Heat, air, melting and a rigid body compile and run through SPIR-V, and agree
    with the CPU after a few steps (f32 on both; sums in other orders)."""
    vk = _run("vulkan", tmp_path, FULL_SCRIPT)
    if "unavailable" in vk:
        pytest.skip(f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path, FULL_SCRIPT)
    assert vk["arch"] == "vulkan"
    assert abs(vk["steps"] - cpu["steps"]) <= 2
    assert vk["bodies"] == cpu["bodies"] == 1
    assert vk["mass"] == pytest.approx(cpu["mass"], rel=1e-5)
    assert cpu["melted"] > 1e-3                                  # the melt stage acted
    assert vk["melted"] == pytest.approx(cpu["melted"], rel=0.02, abs=1e-4)
    assert vk["t_air"] == pytest.approx(cpu["t_air"], abs=0.05)   # degC
    assert vk["t_water"] == pytest.approx(cpu["t_water"], abs=0.05)
    assert vk["thermal"] == pytest.approx(cpu["thermal"], rel=1e-4)
    assert vk["body_z"] == pytest.approx(cpu["body_z"], abs=1e-4)  # metres
    assert vk["z_ice"] == pytest.approx(cpu["z_ice"], abs=1e-4)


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
        pytest.skip(f"no Vulkan device: {vk['unavailable']}")
    cpu = _run("cpu", tmp_path, TRACE_SCRIPT)
    assert vk["arch"] == "vulkan"
    assert vk["wide"] == cpu["wide"]                      # the same tree
    assert vk["hits"] >= 200 and vk["same"] == 400         # every ray as brute force
    # Measured: the same picture to float precision. Without the sphere the mean is
    # 0.7 % higher and the centre 0.24 % lower.
    assert vk["mean"] == pytest.approx(cpu["mean"], rel=2e-3)
    assert vk["centre"] == pytest.approx(cpu["centre"], rel=1e-3)
