"""Files for other tools: a USD stage per run (Blender, Houdini, Omniverse) and a
ParaView series (VTK). Above :mod:`icemelt.io` and :mod:`icemelt.render` (it takes the
camera and sky of the render section); neither imports it: the run loop hands an
:class:`~icemelt.export.interop.InteropExports` to the per-frame outputs."""
