"""Scene section ``rigid``: ice objects as rigid bodies (Tanaka, Sakai & Koshizuka 2007).

Off by default: ice is then a static boundary like solids. The contact model is in
docs/model.md ("Rigid ice") and :mod:`icemelt.rigid.contact`.
"""
from typing import Annotated, Optional

from pydantic import Field, StrictFloat, StrictInt

from icemelt.scene.schema_base import Positive, Strict


class Rigid(Strict):
    """Rigid-body ice: contacts, friction and splitting of bodies cut by melting."""

    enabled: bool = Field(False, description="move each ice object (and each connected piece of it) as a rigid body; default false (ice is a static boundary)")
    stiffness: Optional[Positive(1e12)] = Field(None, description="normal spring constant of one particle contact (N/m); default 1000 m_p |g| / spacing (g at least 9.81 m/s^2, m_p the ice particle mass): a column of 10 particles compresses its contact by 1% of the spacing")
    restitution: Annotated[StrictFloat, Field(gt=0, le=1.0, allow_inf_nan=False)] = Field(0.1, description="coefficient of restitution of a body hitting a solid or another body (-), sets the dashpot of the no-adhesion contact (docs/model.md); default 0.1")
    friction_solid: Annotated[StrictFloat, Field(ge=0, le=10.0, allow_inf_nan=False)] = Field(0.3, description="Coulomb friction coefficient of ice on solids and walls (-); default 0.3")
    friction_ice: Annotated[StrictFloat, Field(ge=0, le=10.0, allow_inf_nan=False)] = Field(0.1, description="Coulomb friction coefficient of ice on ice (-); default 0.1")
    split_every: Annotated[StrictInt, Field(ge=1, le=1_000_000)] = Field(10, description="steps between checks for bodies cut into pieces by melting (-); default 10")
