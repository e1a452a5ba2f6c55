"""icemelt's path tracer against Mitsuba 3 on the reference scenes, back to back.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so \\
        python benchmarks/render_vs_mitsuba.py [--scenes sphere furnace] [--spp 64]
        [--resolution 240 135] [--repeat 3] [--analytic-ground]

The scenes are those of icemelt.render.pathtracer.reference (the written reference:
ice and water dielectrics, a 200 m diffuse ground, a constant sky, a directional
sun, 960 x 540, 11 bounces). Both renderers get the same triangle meshes, the
200 m ground square included (``--analytic-ground``: icemelt renders its analytic
plane z = 0 instead, as in its own scenes; Mitsuba keeps the square). For each
scene, in one process: a small warm-up render of each (compiles the kernels; for
Mitsuba the first ``mi.render`` JIT-compiles), then ``--repeat`` (3) rounds of
icemelt's render (kernel launches plus readback) and Mitsuba's (``mi.render`` plus
the readback to numpy), one after the other, so machine load affects both alike;
each renderer's time is the best of its rounds (load only ever slows a render
down; both renderers are deterministic, so every round gives the same picture).
Prints seconds, the ratio, the mean linear radiance of each (all pixels, and below
the far edge of the 200 m ground square, where the analytic plane and the square
agree) and the RMSE of 4 x 4 block averages below that edge.

Mitsuba is the ``bench`` extra (``pip install icemelt[bench]``); its LLVM backend
needs libLLVM >= 16 (Debian: ``apt-get install libllvm19``, then point
``DRJIT_LIBLLVM_PATH`` at it). Without Mitsuba, only icemelt's half runs.
"""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from icemelt import runtime
from icemelt.render.pathtracer import reference as ref

MITSUBA_VARIANT = "llvm_ad_rgb"


# --------------------------------------------------------------------- icemelt


def icemelt_tracer(name, resolution, spp, plane=False):
    from icemelt.render.pathtracer import PathTracer
    from icemelt.scene.render_schema import Render

    pt = PathTracer(Render.model_validate(ref.render_settings(name, resolution, spp, plane)),
                    bounds=ref.bounds(name))
    pt.set_meshes(ref.meshes(name, plane))
    return pt


def icemelt_render(pt, spp):
    t0 = time.perf_counter()
    img = pt.render(spp)  # launches + readback (to_numpy synchronises)
    return img, time.perf_counter() - t0


# --------------------------------------------------------------------- Mitsuba


def mitsuba_module():
    try:
        import mitsuba as mi
    except ImportError as err:
        print(f"Mitsuba 3 is not installed ({err}); pip install mitsuba", file=sys.stderr)
        return None
    try:
        mi.set_variant(MITSUBA_VARIANT)
    except (ImportError, AttributeError, RuntimeError) as err:
        print(f"Mitsuba variant {MITSUBA_VARIANT} unavailable ({' '.join(str(err).split())}); "
              "set DRJIT_LIBLLVM_PATH to a libLLVM >= 16", file=sys.stderr)
        return None
    return mi


def mitsuba_scene(mi, name, resolution, spp, folder: Path):
    """mi.load_dict of reference scene ``name``; meshes go through PLY files in ``folder``."""
    w, h = resolution
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": ref.MAX_BOUNCES + 1, "rr_depth": 5},
        "sensor": {
            "type": "perspective", "fov_axis": "x", "fov": ref.FOV_X,
            "to_world": mi.ScalarTransform4f().look_at(origin=list(ref.EYE), target=list(ref.TARGET),
                                                       up=[0.0, 1.0, 0.0]),
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"},
                     "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [ref.SKY] * 3}},
    }
    if name != "furnace":
        d["sun"] = {"type": "directional", "direction": list(ref.SUN_TRAVEL),
                    "irradiance": {"type": "rgb", "value": [ref.SUN_IRRADIANCE] * 3}}
    for s in ref.shapes(name):
        path = folder / f"{name}_{s.name}.ply"
        mesh = s.mesh.copy()
        if not s.smooth:  # one vertex per corner, no normals: flat shading in Mitsuba
            mesh = mesh.__class__(mesh.vertices[mesh.faces].reshape(-1, 3),
                                  np.arange(3 * len(mesh.faces)).reshape(-1, 3), process=False)
        mesh.export(path)
        if s.kind in ref.IOR:
            bsdf = {"type": "dielectric", "int_ior": ref.IOR[s.kind], "ext_ior": 1.0}
        else:
            albedo = 1.0 if s.kind == "diffuse" else ref.GROUND_ALBEDO
            bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [albedo] * 3}}
        d[s.name] = {"type": "ply", "filename": str(path), "face_normals": not s.smooth,
                     "bsdf": bsdf}
    return mi.load_dict(d)


def mitsuba_render(mi, scene, spp, seed=0):
    t0 = time.perf_counter()
    img = np.array(mi.render(scene, spp=spp, seed=seed))  # readback forces evaluation
    return img[..., :3].astype(np.float32), time.perf_counter() - t0


# ------------------------------------------------------------------------ main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(ref.SCENES), choices=ref.SCENES)
    ap.add_argument("--resolution", type=int, nargs=2, default=list(ref.RESOLUTION),
                    metavar=("W", "H"))
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--analytic-ground", action="store_true",
                    help="icemelt renders its analytic ground plane instead of the 200 m "
                         "square Mitsuba gets (they differ only above the square's far edge)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed renders per renderer and scene, the best is shown (default 3)")
    ap.add_argument("--out", default=None, help="folder for the linear pictures (.npy)")
    args = ap.parse_args(argv)
    info = runtime.init(args.arch)
    mi = mitsuba_module()
    res = tuple(args.resolution)
    print(f"icemelt on {info.arch} ({info.threads or 'n/a'} CPU threads); Mitsuba "
          f"{getattr(mi, '__version__', 'absent')} {MITSUBA_VARIANT if mi else ''}; "
          f"{res[0]}x{res[1]}, {args.spp} spp; times are the best of {args.repeat} renders each")
    ground_i = ("analytic plane z = 0" if args.analytic_ground
                else f"{2 * ref.GROUND_HALF:g} m square (2 triangles)")
    print(f"ground: icemelt {ground_i}; Mitsuba {2 * ref.GROUND_HALF:g} m square (2 triangles) "
          f"(furnace: no ground); means over all pixels, and (below) under the square's far "
          f"edge, rows {ref.far_edge_row(res)}+")
    print(f"{'scene':<13}{'icemelt s':>10}{'mitsuba s':>10}{'ratio':>7}"
          f"{'mean icemelt':>14}{'mean mitsuba':>14}{'diff %':>8}{'below %':>9}{'block rmse':>11}")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            pt = icemelt_tracer(name, res, args.spp, args.analytic_ground)
            icemelt_render(icemelt_tracer(name, (32, 18), 1, args.analytic_ground), 1)  # compiles
            sc = None
            if mi is not None:
                sc = mitsuba_scene(mi, name, res, args.spp, Path(tmp))
                mitsuba_render(mi, sc, 1)  # JIT compile, not timed
            t_i = t_m = float("inf")
            for _ in range(max(1, args.repeat)):  # alternating, so load hits both alike
                img_i, t = icemelt_render(pt, args.spp)
                t_i = min(t_i, t)
                if sc is not None:
                    img_m, t = mitsuba_render(mi, sc, args.spp)
                    t_m = min(t_m, t)
            st_i = ref.image_stats(img_i)
            line = f"{name:<13}{t_i:>10.2f}"
            if sc is not None:
                st_m = ref.image_stats(img_m)
                diff = 100.0 * (st_i["mean"] / st_m["mean"] - 1.0)
                below = 100.0 * (st_i["mean_below"] / st_m["mean_below"] - 1.0)
                r0 = st_i["block_row"]
                rmse = float(np.sqrt(np.mean((st_i["blocks"][r0:] - st_m["blocks"][r0:]) ** 2)))
                line += (f"{t_m:>10.2f}{t_i / t_m:>7.1f}{st_i['mean']:>14.4f}{st_m['mean']:>14.4f}"
                         f"{diff:>8.2f}{below:>9.2f}{rmse:>11.4f}")
                if args.out:
                    np.save(Path(args.out) / f"{name}_mitsuba.npy", img_m)
            else:
                line += f"{'-':>10}{'-':>7}{st_i['mean']:>14.4f}"
            if args.out:
                np.save(Path(args.out) / f"{name}_icemelt.npy", img_i)
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
