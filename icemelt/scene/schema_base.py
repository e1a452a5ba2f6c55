"""Shared building blocks of the scene schema modules."""
import math
from typing import Annotated, Tuple

from pydantic import BaseModel, ConfigDict, Field, StrictFloat

# StrictFloat: a number is a number; YAML `true` or a quoted "0.02" is rejected
# instead of silently becoming 1.0 or 0.02 (integers are still accepted).
Vec3 = Tuple[StrictFloat, StrictFloat, StrictFloat]
PositiveFloat = Annotated[StrictFloat, Field(gt=0, allow_inf_nan=False)]
# Bounds on magnitudes no scene can need: they keep every product the solver forms
# (h^3, c0 dt, |g| t^2, N cells) finite in float32/int64 instead of overflowing.
#: Largest size or radius of a shape (m).
MAX_SIZE = 1e6
#: Largest coordinate of a point (m), about 1.5 Earth radii.
MAX_COORD = 1e7
#: Largest speed component (m/s), far above the sound speed of any scene.
MAX_SPEED = 1e4
#: Largest acceleration component (m/s^2), about 1000 g.
MAX_ACCEL = 1e4
#: Longest simulated time (s), about 11.6 days.
MAX_DURATION = 1e6
Size = Annotated[StrictFloat, Field(gt=0, le=MAX_SIZE, allow_inf_nan=False)]


def Positive(limit: float):
    """A positive finite number at most ``limit`` (in the field's unit)."""
    return Annotated[StrictFloat, Field(gt=0, le=limit, allow_inf_nan=False)]


class Strict(BaseModel):
    """Base: unknown keys forbidden, no NaN/inf, values checked on assignment."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True)


def _finite3(v):
    if v is None:  # optional vectors
        return v
    if any(not math.isfinite(c) for c in v):
        raise ValueError("components must be finite")
    return v


def bounded3(limit: float):
    """A validator for a Vec3 whose components must be finite and at most ``limit``
    in magnitude (the caller's unit)."""

    def check(v):
        if v is None:
            return v
        if any(not (math.isfinite(c) and abs(c) <= limit) for c in v):
            raise ValueError(f"components must be finite and at most {limit:g} in magnitude")
        return v

    return check


def yaml_scalar(value):
    """``value`` written as a YAML scalar (null, true/false, a number), or None for any
    other type."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return None


def ordered_box(box, message: str):
    """``box`` (with lo, hi) when hi exceeds lo on every axis; else ValueError(message)."""
    if any(h <= l for l, h in zip(box.lo, box.hi)):
        raise ValueError(message)
    return box
