"""Render one frame of a run's USD stage with Blender's Cycles, headless, as imported.

Run with a Python that has ``bpy`` (Blender as a Python module, Python 3.11):

    python docs/images/render_blender.py out/dinosaur/run.usdc FRAME OUT.png [W H SAMPLES]

The stage is imported as File > Import > USD does (camera, sun, sky dome, preview
materials); the only settings made here are the renderer (Cycles on the CPU), the
picture size, the samples and the frame. Used for docs/images/interop_blender.png.
"""
import sys

import bpy


def main(stage, frame, out, width=480, height=270, samples=32):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # as in Blender's startup file: a world, which the importer gives the sky dome
    bpy.context.scene.world = bpy.data.worlds.new("World")
    bpy.ops.wm.usd_import(filepath=stage)
    scene = bpy.context.scene
    scene.camera = scene.objects["camera"]
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = out
    scene.frame_set(frame)
    bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], int(a[1]), a[2], *(int(v) for v in a[3:6]))
