"""Scene keys for heat, melting, the particle air model and heat emitters
(Domaradzki et al. 2014, eq. 1, 4, 5, 6 and Fig. 2b). Temperatures in degC."""
import math
from typing import Annotated, List, Literal, Optional, Tuple, Union

from pydantic import Field, StrictFloat, field_validator, model_validator

from icemelt.scene.schema_base import (ordered_box, MAX_COORD, MAX_DURATION, MAX_SPEED, Positive, Size, Strict, Vec3,
                                       bounded3)

Temperature = Annotated[StrictFloat, Field(ge=-273.15, le=5000, allow_inf_nan=False)]


class Heat(Strict):
    """Conduction between particles of every kind and the ice/water phase change."""

    @model_validator(mode="before")
    @classmethod
    def _retired_keys(cls, data):
        if isinstance(data, dict) and "time_scale" in data:
            raise ValueError(
                "time_scale was retired (it sped up every heat flow but not the air's motion, "
                "so moving air carried no heat): use melt_speedup instead, which divides the "
                "ice's latent heat and heat capacity and leaves the air physical; "
                "docs/model.md, 'Melt speed-up'")
        return data

    enabled: bool = Field(True, description="conduct heat and melt (false: temperatures stay as set)")
    latent_heat: Positive(1e8) = Field(334_000.0, description="latent heat of fusion of ice (J/kg)")
    melting_point: Annotated[StrictFloat, Field(ge=-100, le=100)] = Field(
        0.0, description="melting temperature of ice (degC)")
    refreezing: bool = Field(False, description="water that has given up all its latent heat turns back into ice")
    melt_speedup: Annotated[StrictFloat, Field(ge=1.0, le=1e7)] = Field(
        1.0, description="the ice needs this many times less energy to warm and melt: its latent "
        "heat and heat capacity are divided by it, so it melts about this many times faster "
        "while conduction, the air's motion and every other material stay physical (-): 1 is "
        "physical; larger values show hours of melting in seconds (a visual setting)")
    max_dt: Positive(MAX_DURATION) = Field(1e4, description="largest step when only heat runs (sph.frozen) (s); "
                                  "otherwise time.max_dt applies")


class Air(Strict):
    """The particle air model: air fills the free space of the domain."""

    enabled: bool = Field(False, description="fill the free space of the domain with air particles")
    temperature: Temperature = Field(20.0, description="ambient temperature of the air fill (degC)")
    mass_scale: Annotated[StrictFloat, Field(ge=1.0, le=1000.0)] = Field(
        100.0, description="air particles are this many times heavier than air in the momentum "
        "equation, shrinking the water/air density ratio for the air's own motion (the paper's "
        "heavier air); water and ice feel the air's pressure and drag at its physical density, "
        "and the thermal mass stays physical (-)")
    theta: Annotated[StrictFloat, Field(ge=0.0, le=1.0)] = Field(
        1.0 / 273.15, description="eq. (5): rest density rho0 / (1 + T theta) (1/degC); 1/273.15 "
        "is the ideal gas at constant pressure, 0 switches the model off")
    buoyancy_sigma: Annotated[StrictFloat, Field(ge=0.0, le=1e6)] = Field(
        0.0, description="eq. (6): extra upward acceleration sigma / (T_max - T) on air "
        "(m/s^2 degC); 0 switches it off")
    buoyancy_t_max: Temperature = Field(
        200.0, description="eq. (6): T_max, the highest temperature the model expects (degC)")
    interface: Literal["penetration", "resolved"] = Field(
        "penetration", description="heat exchange of air with ice, water and solids: "
        "'penetration' models the thermal boundary layer the particle spacing cannot resolve "
        "(Higbie's penetration theory over each air particle's contact time, docs/model.md); "
        "'resolved' conducts with the air's conductivity alone")


Emissivity = Annotated[StrictFloat, Field(ge=0.0, le=1.0)]


class Emissivities(Strict):
    """Emissivity of each kind's surface (-); Incropera & DeWitt, Table A.11."""

    ice: Emissivity = Field(0.97, description="ice (-)")
    water: Emissivity = Field(0.96, description="water (-)")
    solid: Emissivity = Field(0.9, description="solid objects, for example stone or "
                              "painted metal (-); the domain walls are the room")


class Radiation(Strict):
    """Thermal radiation between the surfaces of ice, water and solid objects and the
    room (icemelt.thermal.radiation; docs/model.md, 'Thermal radiation')."""

    enabled: bool = Field(False, description="exchange radiation with the room, an "
                          "enclosure at ambient_temperature, and with solid objects held at "
                          "a set temperature")
    ambient_temperature: Optional[Temperature] = Field(
        None, description="temperature of the room's surfaces (degC); default: the air's "
        "(air.temperature)")
    emissivity: Emissivities = Field(default_factory=Emissivities,
                                     description="emissivity per kind (-)")


class EmitterBox(Strict):
    type: Literal["box"] = Field(description="an axis-aligned box")
    lo: Vec3 = Field(description="lower corner (m); components at most 1e7 in magnitude")
    hi: Vec3 = Field(description="upper corner (m); components at most 1e7 in magnitude")

    _f = field_validator("lo", "hi")(bounded3(MAX_COORD))

    @model_validator(mode="after")
    def _ordered(self):
        return ordered_box(self, "hi must exceed lo on every axis")

    @property
    def volume(self) -> float:
        return float(math.prod(h - l for l, h in zip(self.lo, self.hi)))


class EmitterSphere(Strict):
    type: Literal["sphere"] = Field(description="a sphere")
    center: Vec3 = Field(description="centre (m); components at most 1e7 in magnitude")
    radius: Size = Field(description="radius (m)")

    _f = field_validator("center")(bounded3(MAX_COORD))

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * math.pi * self.radius ** 3


EmitterRegion = Annotated[Union[EmitterBox, EmitterSphere], Field(discriminator="type")]


class Emitter(Strict):
    """A heat source (the paper's Fig. 2b): heats and pushes the air in its region."""

    name: Optional[str] = Field(None, description="label for logs; default emitter<index>")
    region: EmitterRegion = Field(description="where it acts: box (lo, hi) or sphere (center, radius)")
    temperature: Optional[Temperature] = Field(
        None, description="air in the region is driven to this temperature (degC)")
    power: Optional[Annotated[StrictFloat, Field(ge=0, le=1e9, allow_inf_nan=False)]] = Field(
        None, description="or: heat delivered to the air in the region (W), shared by volume")
    relax_time: Positive(MAX_DURATION) = Field(
        0.05, description="time constant of the drive toward temperature and push velocity (s)")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="push velocity given to air in the region (m/s); components at most 1e4 in magnitude")
    schedule: List[Tuple[StrictFloat, StrictFloat]] = Field(
        default_factory=list, description="on intervals [[t_on, t_off], ...] (s), each with "
        "t_off > t_on >= 0, in time order and not overlapping; empty = always on")

    _f = field_validator("velocity")(bounded3(MAX_SPEED))

    @field_validator("schedule")
    @classmethod
    def _intervals(cls, schedule):
        """Refused rather than merged: an interval out of order or overlapping another
        is most likely a typing error, whose intent cannot be guessed."""
        for i, (on, off) in enumerate(schedule):
            if not (math.isfinite(on) and math.isfinite(off) and off > on):
                raise ValueError(f"interval {i} [{on:g}, {off:g}]: give [t_on, t_off] with "
                                 f"t_off > t_on")
            if on < 0:
                raise ValueError(f"interval {i} [{on:g}, {off:g}] starts before the run "
                                 f"(t = 0)")
            if i > 0 and on < schedule[i - 1][1]:
                prev = schedule[i - 1]
                how = "overlaps" if on > prev[0] else "comes before"
                raise ValueError(f"interval {i} [{on:g}, {off:g}] {how} interval {i - 1} "
                                 f"[{prev[0]:g}, {prev[1]:g}]; give the intervals in time "
                                 f"order, not overlapping (join overlapping ones)")
        return schedule

    @model_validator(mode="after")
    def _source(self):
        if (self.temperature is None) == (self.power is None):
            raise ValueError("give exactly one of 'temperature' or 'power'")
        return self

    def active(self, t: float) -> bool:
        return not self.schedule or any(on <= t < off for on, off in self.schedule)
