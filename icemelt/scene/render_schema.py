"""Scene keys for pictures: camera, lights, materials, samples."""
from pydantic import Field

from icemelt.scene.schema_base import Strict


class Render(Strict):
    """Offline frames (path tracer) and previews (GGUI raster)."""
