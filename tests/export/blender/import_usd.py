"""Run by a Python that has ``bpy`` (Blender as a module): import a USD stage the way
File > Import > USD does (with Guides ticked, for the particles), headless, and save what Blender sees to an npz.

    python import_usd.py STAGE.usdc OUT.npz FRAME [FRAME ...]

OUT.npz: names (object names, str), types (object types, str), frame_start,
frame_end, fps, world_nodes (node types of the world: the sky dome),
camera_fov_y (degrees), and per asked frame ``ice_<f>`` ((V, 3) float64 world-space vertices
of the evaluated ice mesh, m), ``water_<f>`` likewise.
"""
import sys

import bpy
import numpy as np


def evaluated_vertices(obj, depsgraph):
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, np.float64)
        mesh.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        m = np.array(ev.matrix_world)
        return co @ m[:3, :3].T + m[:3, 3]
    finally:
        ev.to_mesh_clear()


def main(stage, out, frames):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # the importer turns a dome light into the world's nodes only when there is a world
    bpy.context.scene.world = bpy.data.worlds.new("World")
    result = bpy.ops.wm.usd_import(filepath=stage, import_guide=True)
    if "FINISHED" not in result:
        raise SystemExit(f"usd_import returned {result}")
    scene = bpy.context.scene
    data = {"names": np.array([o.name for o in scene.objects]),
            "types": np.array([o.type for o in scene.objects]),
            "frame_start": scene.frame_start, "frame_end": scene.frame_end,
            "fps": scene.render.fps / scene.render.fps_base,
            "world_nodes": np.array([n.type for n in scene.world.node_tree.nodes]),
            "camera_fov_y": np.degrees(scene.objects["camera"].data.angle_y)}
    for f in frames:
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for kind in ("ice", "water"):
            obj = scene.objects.get(kind)
            if obj is not None:
                data[f"{kind}_{f}"] = evaluated_vertices(obj, depsgraph)
    np.savez(out, **data)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], [int(a) for a in sys.argv[3:]])
