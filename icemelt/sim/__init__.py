"""The engine: from a scene to a stepping simulation. ``builder`` turns the scene into a
``Model`` (meshes voxelized, constants fixed, memory checked against ``limits``),
``materials`` holds the per-kind table, ``solver.Simulation`` allocates the fields and
runs the stage list of the physics packages (``sph``, ``thermal``, ``rigid``)."""
