"""Scene keys for surfaces extracted from particles (marching cubes)."""
from typing import Optional

from pydantic import Field

from icemelt.scene.schema_base import PositiveFloat, Strict


class Surface(Strict):
    """How particle sets become triangle meshes (one mesh per kind per frame)."""

    grid_spacing: Optional[PositiveFloat] = Field(
        None, description="cell size of the marching-cubes grid (m); default half the particle spacing")
