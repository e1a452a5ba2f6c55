"""Shared building blocks of the scene schema modules."""
import math
from typing import Annotated, Tuple

from pydantic import BaseModel, ConfigDict, Field, StrictFloat

# StrictFloat: a number is a number; YAML `true` or a quoted "0.02" is rejected
# instead of silently becoming 1.0 or 0.02 (integers are still accepted).
Vec3 = Tuple[StrictFloat, StrictFloat, StrictFloat]
PositiveFloat = Annotated[StrictFloat, Field(gt=0, allow_inf_nan=False)]


class Strict(BaseModel):
    """Base: unknown keys forbidden, no NaN/inf, values checked on assignment."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True)


def _finite3(v):
    if v is None:  # optional vectors
        return v
    if any(not math.isfinite(c) for c in v):
        raise ValueError("components must be finite")
    return v
