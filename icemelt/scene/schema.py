"""Scene schema: strict pydantic models, SI units, temperatures in degrees Celsius.

Every field documents its unit and default; unknown keys are rejected with their
key path. Coordinates are z-up (gravity defaults to -z), as in Blender.
Defaults for materials come from shared/REFERENCES.md (CRC Handbook values near 0 degC).
"""
from __future__ import annotations

import math
from typing import Annotated, List, Literal, Optional, Union

from pydantic import Field, StrictFloat, StrictInt, field_validator, model_validator

from icemelt.scene.render_schema import Render
from icemelt.scene.rigid_schema import Rigid
from icemelt.scene.schema_base import (ordered_box, MAX_ACCEL, MAX_COORD, MAX_DURATION, MAX_SIZE, MAX_SPEED,
                                       Positive, Size, Strict, Vec3, _finite3,
                                       bounded3)
from icemelt.scene.surface_schema import Surface
from icemelt.scene.thermal_schema import Air, Emitter, Heat, Radiation


#: Longest scene or object name (characters).
MAX_NAME = 100
#: Smallest particle spacing (m).
MIN_SPACING = 1e-6


class Domain(Strict):
    """The simulation box; closed by solid walls of boundary particles."""

    lo: Vec3 = Field((0.0, 0.0, 0.0), description="lower corner (m); components at most 1e7 in magnitude")
    hi: Vec3 = Field((1.0, 1.0, 1.0), description="upper corner (m); components at most 1e7 in magnitude")
    wall_temperature: Optional[Annotated[StrictFloat, Field(ge=-273.15, le=5000, allow_inf_nan=False)]] = Field(
        None, description="walls held at this temperature (degC); default: insulated walls")

    _f = field_validator("lo", "hi")(bounded3(MAX_COORD))

    @model_validator(mode="after")
    def _ordered(self):
        return ordered_box(self, "domain.hi must exceed domain.lo on every axis")


class Time(Strict):
    """Simulated time, output rate and time-step control."""

    duration: Optional[Annotated[StrictFloat, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)]] = Field(None, description="simulated time (s), at most 1e6 s and 1000000 frames at fps; default 2 s when frames is not given")
    frames: Optional[Annotated[StrictInt, Field(ge=1, le=1_000_000)]] = Field(None, description="number of output frames (a whole number); overrides duration; frames / fps at most 1e6 s")
    fps: Annotated[StrictFloat, Field(gt=0, le=10_000)] = Field(30.0, description="output frames per simulated second (1/s)")
    cfl: Annotated[StrictFloat, Field(gt=0, le=1.0)] = Field(0.4, description="Courant number for the acoustic/velocity limit (-)")
    max_dt: Positive(MAX_DURATION) = Field(2e-3, description="largest time step allowed (s)")
    min_dt: Positive(MAX_DURATION) = Field(1e-7, description="a time step below this stops the run as a blow-up (s); at most max_dt")

    @model_validator(mode="after")
    def _consistent(self):
        if self.min_dt > self.max_dt:
            raise ValueError(f"time.min_dt ({self.min_dt:g} s) must not exceed time.max_dt "
                             f"({self.max_dt:g} s)")
        if self.frames is None and self.duration is not None and self.duration * self.fps > 1_000_000.5:
            raise ValueError(f"time.duration * time.fps gives {self.duration * self.fps:.3g} "
                             f"frames, at most 1000000")
        # the cap holds whichever keys set the duration (frames and fps, or the default)
        if self.n_frames / self.fps > MAX_DURATION * (1 + 1e-12):
            raise ValueError(f"{self.n_frames} frames at time.fps {self.fps:g} are "
                             f"{self.n_frames / self.fps:.3g} s of simulated time, at most "
                             f"{MAX_DURATION:g} s; raise time.fps or give fewer frames")
        return self

    @property
    def n_frames(self) -> int:
        if self.frames is not None:
            return int(self.frames)
        return max(1, int(round((self.duration if self.duration is not None else 2.0) * self.fps)))


class SPH(Strict):
    """Weakly compressible SPH settings (paper eq. 2-4; kernels in docs/model.md)."""

    smoothing_ratio: Annotated[StrictFloat, Field(ge=1.5, le=3.0)] = Field(2.0, description="kernel support radius h over particle spacing (-); 2.0 gives about 33 neighbours")
    sound_speed: Optional[Positive(1e6)] = Field(None, description="numerical speed of sound (m/s); default from what can move fast: 10*sqrt(2 g H) for the highest water H above the floor, 5*sqrt(2 g H) for the highest ice (melt water falling from it), 10 times the emitters' push speeds, the buoyant speed of the air and the fastest initial speed (docs/model.md)")
    artificial_viscosity: Annotated[StrictFloat, Field(ge=0, le=1)] = Field(0.02, description="Monaghan artificial viscosity alpha (-) added to the physical viscosity for stability")
    clamp_negative_pressure: bool = Field(True, description="clip negative water pressure to zero at free surfaces (avoids tensile clumping); air is always clipped, eq. (4)")
    frozen: bool = Field(False, description="hold every particle still: only heat and phase change run (conduction studies)")


class Material(Strict):
    """Physical constants of one material."""

    density: Positive(1e5) = Field(description="rest density (kg/m^3)")
    viscosity: Annotated[StrictFloat, Field(ge=0, le=1e6, allow_inf_nan=False)] = Field(0.0, description="dynamic viscosity (Pa s)")
    conductivity: Annotated[StrictFloat, Field(ge=0, le=1e5, allow_inf_nan=False)] = Field(0.0, description="thermal conductivity (W/(m K))")
    heat_capacity: Positive(1e6) = Field(1000.0, description="specific heat capacity (J/(kg K))")


def _water() -> Material:
    return Material(density=999.84, viscosity=1.79e-3, conductivity=0.561, heat_capacity=4218.0)


def _ice() -> Material:
    return Material(density=916.7, viscosity=0.0, conductivity=2.18, heat_capacity=2050.0)


def _air() -> Material:
    return Material(density=1.293, viscosity=1.7e-5, conductivity=0.0243, heat_capacity=1005.0)


def _solid() -> Material:
    # Default support material: a stone-like solid (granite-ish), only its thermal
    # constants matter; it never moves.
    return Material(density=2700.0, viscosity=0.0, conductivity=2.8, heat_capacity=790.0)


class Materials(Strict):
    """Materials by kind; each defaults to its physical value near 0 degC."""

    water: Material = Field(default_factory=_water, description="liquid water")
    ice: Material = Field(default_factory=_ice, description="ice Ih (a boundary of the fluid: viscosity must stay 0)")
    air: Material = Field(default_factory=_air, description="air at 1 atm")
    solid: Material = Field(default_factory=_solid, description="static solids (supports, walls; a boundary of the fluid: viscosity must stay 0)")

    @model_validator(mode="after")
    def _boundary_viscosity(self):
        # ice and solids are boundaries of the fluid: at them the fluid's own viscosity
        # acts (no slip), so a viscosity given for them would be silently ignored
        for name in ("ice", "solid"):
            if getattr(self, name).viscosity != 0.0:
                raise ValueError(
                    f"{name}.viscosity is not used: {name} is a boundary of the fluid, where "
                    f"the fluid's own viscosity acts (no slip); leave it out")
        return self


class Box(Strict):
    """A rectangular box centred on its local origin."""

    type: Literal["box"] = Field(description="selects this shape: box")
    size: Vec3 = Field(description="edge lengths before scaling (m), each at most 1e6")

    @field_validator("size")
    @classmethod
    def _pos(cls, v):
        if any(not (math.isfinite(c) and 0 < c <= MAX_SIZE) for c in v):
            raise ValueError(f"every size component must be a positive number, at most {MAX_SIZE:g}")
        return v


class Sphere(Strict):
    """A sphere centred on its local origin."""

    type: Literal["sphere"] = Field(description="selects this shape: sphere")
    radius: Size = Field(description="radius before scaling (m)")


class Cylinder(Strict):
    """A cylinder along the local z axis, centred on its local origin."""

    type: Literal["cylinder"] = Field(description="selects this shape: cylinder")
    radius: Size = Field(description="radius (m)")
    height: Size = Field(description="length along the local z axis (m)")


class Capsule(Strict):
    """A capsule (cylinder with hemispherical caps) along the local z axis, centred on its local origin."""

    type: Literal["capsule"] = Field(description="selects this shape: capsule")
    radius: Size = Field(description="radius of the caps (m)")
    height: Size = Field(description="length of the cylindrical part along local z (m)")


Primitive = Annotated[Union[Box, Sphere, Cylinder, Capsule], Field(discriminator="type")]
Kind = Literal["ice", "water", "solid", "air"]


class SceneObject(Strict):
    """An object made of particles: a mesh file or a primitive, placed in the scene.

    The transform applies scale, then rotation (XYZ Euler angles, degrees), then the
    translation ``position``; the shape's local origin is its centre for primitives
    and the file's origin for meshes.
    """

    name: Optional[str] = Field(None, description="label used in logs and exports, at most 100 printable characters; default object<index>")
    kind: Kind = Field(description="ice | water | solid | air (air: a region of air at its own temperature)")
    mesh: Optional[str] = Field(None, description="path of a triangle mesh (obj, ply, stl, glb, off), relative to the scene file")
    primitive: Optional[Primitive] = Field(None, description="a primitive shape instead of a mesh")
    scale: Union[Size, Vec3] = Field(1.0, description="uniform or per-axis scale (-), at most 1e6")
    rotation: Vec3 = Field((0.0, 0.0, 0.0), description="XYZ Euler angles (degrees)")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="translation (m); components at most 1e7 in magnitude")
    temperature: Annotated[StrictFloat, Field(ge=-273.15, le=5000, allow_inf_nan=False)] = Field(
        0.0, description="initial temperature (degC)")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="initial velocity of water or ice (m/s); components at most 1e4 in magnitude")
    fixed_temperature: bool = Field(False, description="solids only: hold the temperature (e.g. the paper's 0 degC supports)")
    insulated: bool = Field(False, description="solids only: exchange no heat")

    _f = field_validator("rotation")(_finite3)
    _p = field_validator("position")(bounded3(MAX_COORD))
    _v = field_validator("velocity")(bounded3(MAX_SPEED))
    _n = field_validator("name")(lambda v: _label(v, "an object name"))

    @field_validator("scale")
    @classmethod
    def _scale(cls, v):
        if isinstance(v, tuple) and any(not (math.isfinite(c) and 0 < c <= MAX_SIZE) for c in v):
            raise ValueError(f"every scale component must be a positive number, at most {MAX_SIZE:g}")
        return v

    @model_validator(mode="after")
    def _one_source(self):
        if (self.mesh is None) == (self.primitive is None):
            raise ValueError("give exactly one of 'mesh' or 'primitive'")
        if self.kind != "solid" and (self.fixed_temperature or self.insulated):
            raise ValueError("fixed_temperature and insulated apply to solid objects only")
        if self.fixed_temperature and self.insulated:
            raise ValueError("a solid is either fixed_temperature or insulated, not both")
        return self


class WaterBlock(Strict):
    """An axis-aligned box filled with water on the particle lattice."""

    lo: Vec3 = Field(description="lower corner (m); components at most 1e7 in magnitude")
    hi: Vec3 = Field(description="upper corner (m); components at most 1e7 in magnitude")
    temperature: Annotated[StrictFloat, Field(ge=-273.15, le=5000, allow_inf_nan=False)] = Field(
        20.0, description="initial temperature (degC)")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="initial velocity (m/s); components at most 1e4 in magnitude")

    _f = field_validator("lo", "hi")(bounded3(MAX_COORD))
    _v = field_validator("velocity")(bounded3(MAX_SPEED))

    @model_validator(mode="after")
    def _ordered(self):
        return ordered_box(self, "hi must exceed lo on every axis")


def _label(v: Optional[str], what: str) -> Optional[str]:
    """``v`` if it is a short printable label (names become folders and log text)."""
    if v is not None:
        if len(v) > MAX_NAME:
            raise ValueError(f"{what} has at most {MAX_NAME} characters ({len(v)} given)")
        if not v.isprintable():
            raise ValueError(f"{what} must be printable text (no control characters or "
                             f"lone surrogates)")
    return v


ExportFormat = Literal["npz", "ply", "mesh-ply", "obj", "usd", "vtk"]


class Output(Strict):
    """What a run writes (relative paths are taken from the working directory)."""

    dir: str = Field("out", description="parent folder of the run folder out/<scene name>/")
    export: List[ExportFormat] = Field(default_factory=lambda: ["npz"], description="files per frame: npz, ply (particles); mesh-ply, obj (surfaces per kind, see surface); usd (one stage run.usdc for Blender and Houdini), vtk (ParaView series particles.pvd), see docs/interop.md")
    every: Annotated[StrictInt, Field(ge=1, le=1_000_000)] = Field(1, description="write particle files every N frames (-)")
    checkpoint_every: Annotated[StrictInt, Field(ge=1, le=1_000_000)] = Field(10, description="write checkpoint.npz (full state, for icemelt run --resume) every N frames and at the end (-); default 10")


class Scene(Strict):
    """A whole scene file."""

    name: Optional[str] = Field(None, description="scene name, used for the run folder: at most 100 printable characters, no '/', '\\', '.' or '..'; default: the file name without extension (made such a name)")
    description: str = Field("", description="free text")
    domain: Domain = Field(default_factory=Domain, description="simulation box")
    spacing: Annotated[StrictFloat, Field(gt=0, le=10.0, allow_inf_nan=False)] = Field(0.02, description="particle spacing (m), at least 1e-6")
    gravity: Vec3 = Field((0.0, 0.0, -9.81), description="gravitational acceleration (m/s^2), z up; components at most 1e4 in magnitude")
    time: Time = Field(default_factory=Time, description="time and frames")
    sph: SPH = Field(default_factory=SPH, description="SPH settings")
    materials: Materials = Field(default_factory=Materials, description="material constants")
    objects: List[SceneObject] = Field(default_factory=list, description="meshes and primitives")
    water_blocks: List[WaterBlock] = Field(default_factory=list, description="boxes of water")
    heat: Heat = Field(default_factory=Heat, description="conduction and melting")
    air: Air = Field(default_factory=Air, description="the particle air model")
    radiation: Radiation = Field(default_factory=Radiation,
                                 description="thermal radiation of surfaces (off by default)")
    emitters: List[Emitter] = Field(default_factory=list, description="heat sources")
    rigid: Rigid = Field(default_factory=Rigid, description="rigid-body ice (contacts, friction, splitting); off by default")
    output: Output = Field(default_factory=Output, description="output settings")
    surface: Surface = Field(default_factory=Surface, description="marching-cubes surfaces")
    render: Render = Field(default_factory=Render, description="pictures: camera, lights, samples")

    _g = field_validator("gravity")(bounded3(MAX_ACCEL))

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v):
        # The name becomes a folder under output.dir: it must not climb out of it.
        if v is not None and (v.strip() in ("", ".", "..") or any(c in v for c in "/\\\0")):
            raise ValueError("must be a plain folder name (not empty, no '/', '\\', '.' or '..')")
        return _label(v, "a scene name")

    @model_validator(mode="after")
    def _spacing_vs_domain(self):
        if self.spacing < MIN_SPACING:  # lattice indices must fit int64 (MAX_COORD / spacing)
            raise ValueError(f"spacing ({self.spacing:g} m) must be at least {MIN_SPACING:g} m")
        ext = [h - l for l, h in zip(self.domain.lo, self.domain.hi)]
        if self.spacing * 4 > min(ext):
            raise ValueError(
                f"spacing ({self.spacing:g} m) must be at most a quarter of the smallest "
                f"domain extent ({min(ext):g} m)")
        return self
