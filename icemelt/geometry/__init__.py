"""Geometry: mesh loading, primitives, transforms and solid voxelization on the lattice.

Lattice convention: the point of integer index (i, j, k) is at
``origin + spacing * ((i, j, k) + 0.5)`` (m); indices may be negative.

The voxelizer is ``icemelt.geometry.voxelize.voxelize``; the package does not
re-export it, so that ``icemelt.geometry.voxelize`` stays the module.
"""
from icemelt.geometry import voxelize
from icemelt.geometry.meshio import MeshError, load_mesh, prepare_mesh
from icemelt.geometry.primitives import primitive_mesh, transform_mesh
from icemelt.geometry.voxelize import lattice_points

__all__ = ["MeshError", "load_mesh", "prepare_mesh", "primitive_mesh", "transform_mesh",
           "lattice_points", "voxelize"]
