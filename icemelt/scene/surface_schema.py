"""Scene keys for surfaces extracted from particles (marching cubes).

The surface is the zero level set of Zhu & Bridson's (2005) field, built by
:mod:`icemelt.surface.field`; ``radius`` and ``min_weight`` are its two knobs.
"""
from typing import Annotated, List, Literal, Optional

from pydantic import Field, StrictFloat

from icemelt.scene.schema_base import PositiveFloat, Strict

#: Kinds that can be given a surface mesh.
SurfaceKind = Literal["ice", "water"]
#: Mesh file formats.
MeshFormat = Literal["ply", "obj"]


class Surface(Strict):
    """How particle sets become triangle meshes (one mesh per kind per frame)."""

    grid_spacing: Optional[PositiveFloat] = Field(
        None, description="cell size of the marching-cubes grid (m); default half the particle spacing")
    radius: Optional[Annotated[StrictFloat, Field(ge=0.25, le=1.5, allow_inf_nan=False)]] = Field(
        None, description="particle radius in particle spacings (-); default 13/24, which puts "
                          "the faces of a lattice block half a spacing outside its last particle layer")
    min_weight: Annotated[StrictFloat, Field(gt=0, le=0.5, allow_inf_nan=False)] = Field(
        0.1, description="kernel weight sum below which the field is pushed outside (-); "
                         "removes blobs between particles 2.5 or more spacings apart")
    kinds: List[SurfaceKind] = Field(
        default_factory=lambda: ["ice", "water"],
        description="kinds that get a mesh per frame (-): ice, water")
    format: MeshFormat = Field("ply", description="mesh file format (-): ply or obj")
