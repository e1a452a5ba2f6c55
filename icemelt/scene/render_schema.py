"""Scene keys for pictures: camera, lights, materials, samples.

Colours are linear RGB triples. Radiance has no absolute unit here: the sky and
the sun are given in the same linear unit ("radiance unit", ru), so that a
uniform sky of colour ``[1, 1, 1]`` seen directly maps to a pixel value of 1
before tone mapping. The sun's ``intensity`` is an irradiance in ru * sr (the
radiance of its disc times its solid angle).
"""
import math
from typing import Annotated, Literal, Optional, Tuple

from pydantic import Field, StrictFloat, StrictInt, field_validator, model_validator

from icemelt.scene.schema_base import PositiveFloat, Strict, Vec3, _finite3

#: Values of ``render.mode`` (``none``: no pictures while simulating).
RenderMode = Literal["none", "path", "raster"]

UnitFloat = Annotated[StrictFloat, Field(ge=0, le=1, allow_inf_nan=False)]
NonNegFloat = Annotated[StrictFloat, Field(ge=0, allow_inf_nan=False)]
Pixels = Annotated[StrictInt, Field(ge=1, le=16384)]


def _unit_rgb(v):
    _finite3(v)
    if any(not 0.0 <= c <= 1.0 for c in v):
        raise ValueError("every component must be between 0 and 1")
    return v


def _non_negative_rgb(v):
    _finite3(v)
    if any(c < 0 for c in v):
        raise ValueError("every component must be >= 0")
    return v


class Camera(Strict):
    """A pinhole or thin-lens camera; z is up."""

    position: Optional[Vec3] = Field(None, description="eye position (m); default: framed on the domain, seen from the -y side and above")
    look_at: Optional[Vec3] = Field(None, description="point the camera looks at (m); default: the centre of the domain")
    up: Vec3 = Field((0.0, 0.0, 1.0), description="world direction that appears up in the picture (-)")
    fov: Annotated[StrictFloat, Field(gt=1, lt=179)] = Field(40.0, description="vertical field of view (degrees)")
    aperture: NonNegFloat = Field(0.0, description="lens diameter for depth of field (m); 0 = pinhole, everything sharp")
    focus_distance: Optional[PositiveFloat] = Field(None, description="distance of the sharp plane from the eye (m); default: |look_at - position|")

    _f = field_validator("position", "look_at", "up")(_finite3)

    @model_validator(mode="after")
    def _directions(self):
        if math.hypot(*self.up) == 0:
            raise ValueError("up must not be the zero vector")
        if self.position is not None and self.look_at is not None:
            d = [a - b for a, b in zip(self.look_at, self.position)]
            n = math.hypot(*d)
            if n == 0:
                raise ValueError("look_at must differ from position")
            u = math.hypot(*self.up)
            cross = math.hypot(d[1] * self.up[2] - d[2] * self.up[1],
                               d[2] * self.up[0] - d[0] * self.up[2],
                               d[0] * self.up[1] - d[1] * self.up[0])
            if cross < 1e-6 * n * u:
                raise ValueError("up must not be parallel to the view direction")
        return self


class Sky(Strict):
    """Light from every direction not blocked by geometry (environment)."""

    type: Literal["procedural", "uniform", "image"] = Field("procedural", description="procedural (zenith-to-horizon gradient), uniform (one colour) or image (an equirectangular HDR/EXR/PNG file)")
    path: Optional[str] = Field(None, description="equirectangular (lat-long, z up) image for type image, relative to the scene file; .hdr, .exr or .png (8-bit images are taken as sRGB)")
    intensity: NonNegFloat = Field(1.0, description="multiplier on the sky radiance (-)")
    color: Vec3 = Field((1.0, 1.0, 1.0), description="radiance of the uniform sky (ru, linear RGB)")
    zenith: Vec3 = Field((0.08, 0.17, 0.40), description="procedural sky radiance straight up (ru, linear RGB)")
    horizon: Vec3 = Field((0.34, 0.38, 0.46), description="procedural sky radiance at the horizon (ru, linear RGB)")
    below: Vec3 = Field((0.10, 0.09, 0.08), description="procedural sky radiance below the horizon (ru, linear RGB)")
    rotation: StrictFloat = Field(0.0, description="turns the sky image about the z axis (degrees)")

    _rgb = field_validator("color", "zenith", "horizon", "below")(_non_negative_rgb)

    @model_validator(mode="after")
    def _image_path(self):
        if self.type == "image" and not self.path:
            raise ValueError("sky type 'image' needs a path")
        return self


class Sun(Strict):
    """A distant disc light, sampled directly at every diffuse or glossy hit."""

    direction: Vec3 = Field((-0.60, 0.35, 0.72), description="direction towards the sun, need not be normalised (-)")
    intensity: NonNegFloat = Field(2.5, description="irradiance on a plane facing the sun (ru * sr); 0 switches the sun off")
    color: Vec3 = Field((1.0, 0.95, 0.88), description="colour of the sun, multiplies intensity (-, linear RGB)")
    angular_size: Annotated[StrictFloat, Field(gt=0, le=45)] = Field(0.53, description="apparent diameter of the disc (degrees); larger gives softer shadows")

    _f = field_validator("direction")(_finite3)
    _rgb = field_validator("color")(_non_negative_rgb)

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if math.hypot(*v) == 0:
            raise ValueError("direction must not be the zero vector")
        return v


class Ground(Strict):
    """An infinite horizontal plane, opaque, diffuse plus a glossy lobe."""

    enabled: bool = Field(True, description="draw the ground plane")
    height: Optional[StrictFloat] = Field(None, description="z of the plane (m); default: the domain floor, domain.lo z")
    albedo: Vec3 = Field((0.35, 0.35, 0.35), description="diffuse reflectance (-, linear RGB)")
    glossy: UnitFloat = Field(0.04, description="reflectance of the glossy lobe (-)")
    roughness: Annotated[StrictFloat, Field(ge=0.02, le=1)] = Field(0.5, description="GGX roughness of the glossy lobe, alpha = roughness^2 (-)")

    _rgb = field_validator("albedo")(_unit_rgb)

    @model_validator(mode="after")
    def _energy(self):
        if max(self.albedo) + self.glossy > 1.0 + 1e-9:
            raise ValueError("albedo + glossy must not exceed 1 (the surface would create light)")
        return self


class Dielectric(Strict):
    """A clear medium with a smooth surface: Fresnel reflection, refraction, absorption."""

    ior: Annotated[StrictFloat, Field(ge=1.0, le=3.0)] = Field(1.31, description="index of refraction (-)")
    absorption: Vec3 = Field((0.6, 0.1, 0.03), description="Beer-Lambert absorption coefficient per channel, red green blue (1/m)")

    _rgb = field_validator("absorption")(_non_negative_rgb)


class Opaque(Strict):
    """An opaque surface: a Lambert lobe plus a GGX glossy lobe."""

    diffuse: Vec3 = Field((0.55, 0.5, 0.45), description="diffuse albedo (-, linear RGB)")
    glossy: Vec3 = Field((0.04, 0.04, 0.04), description="albedo of the glossy lobe (-, linear RGB)")
    roughness: Annotated[StrictFloat, Field(ge=0.02, le=1)] = Field(0.4, description="GGX roughness, alpha = roughness^2 (-)")

    _rgb = field_validator("diffuse", "glossy")(_unit_rgb)

    @model_validator(mode="after")
    def _energy(self):
        if any(d + g > 1.0 + 1e-9 for d, g in zip(self.diffuse, self.glossy)):
            raise ValueError("diffuse + glossy must not exceed 1 in any channel")
        return self


class RenderMaterials(Strict):
    """Looks of the surfaces: ice and water meshes, static solids."""

    ice: Dielectric = Field(default_factory=lambda: Dielectric(ior=1.31, absorption=(0.6, 0.1, 0.03)),
                            description="ice: IOR 1.31, absorption (1/m) roughly that of clear ice at 650/550/450 nm")
    water: Dielectric = Field(default_factory=lambda: Dielectric(ior=1.33, absorption=(0.34, 0.06, 0.01)),
                              description="water: IOR 1.33, absorption (1/m) of pure water at 650/550/450 nm (Pope & Fry 1997)")
    solid: Opaque = Field(default_factory=Opaque, description="solid objects (supports)")


class Raster(Strict):
    """The GGUI preview (``--render raster``): particles as spheres."""

    particle_radius: Optional[PositiveFloat] = Field(None, description="radius of a drawn particle (m); default half the particle spacing")
    background: Vec3 = Field((0.1, 0.1, 0.12), description="background colour (-, sRGB)")

    _rgb = field_validator("background")(_unit_rgb)


class Render(Strict):
    """Offline frames (path tracer) and previews (GGUI raster)."""

    mode: RenderMode = Field("none", description="pictures written by `icemelt run`: none, path (path tracer) or raster (GGUI preview); --render overrides it")
    camera: Camera = Field(default_factory=Camera, description="camera")
    resolution: Tuple[Pixels, Pixels] = Field((960, 540), description="picture width and height (pixels)")
    spp: Annotated[StrictInt, Field(ge=1, le=1_000_000)] = Field(64, description="path-traced samples per pixel (-)")
    max_depth: Annotated[StrictInt, Field(ge=1, le=1024)] = Field(16, description="most bounces of a path (-); Russian roulette ends most paths earlier")
    seed: Annotated[StrictInt, Field(ge=0, le=2**31 - 1)] = Field(0, description="random seed of the sampler (-); the same seed gives the same picture")
    sky: Sky = Field(default_factory=Sky, description="sky light")
    sun: Sun = Field(default_factory=Sun, description="sun light")
    ground: Ground = Field(default_factory=Ground, description="ground plane")
    tone_mapping: Literal["aces", "filmic"] = Field("aces", description="curve from radiance to display: aces (Narkowicz 2015 fit) or filmic (Hable 2010)")
    exposure: Annotated[StrictFloat, Field(ge=-20, le=20)] = Field(0.0, description="exposure compensation (EV stops): radiance is scaled by 2^exposure before tone mapping")
    denoise: bool = Field(True, description="filter every path-traced frame with Intel Open Image Denoise (pyoidn; CUDA when Taichi runs there, else the CPU), guided by the first-hit albedo and normal the path tracer writes; false keeps the raw mean of the samples")
    denoise_quality: Literal["high", "balanced", "fast"] = Field("high", description="Open Image Denoise quality: high (best, slowest), balanced (about a third of the time on a CPU, for previews) or fast")
    clamp: Optional[PositiveFloat] = Field(None, description="largest radiance one path sample may add to a pixel (ru); brighter samples are scaled down to it and counted in the log. Default none: unbiased. An opt-in cut of the sun glints seen through ice (docs/rendering.md); it removes energy")
    transparent_shadows: bool = Field(True, description="sun shadow rays pass straight through ice and water, dimmed by Fresnel transmission and absorption (no refraction), so pools and ice are lit by the sun; false: they block it (physically exact but dark without caustics)")
    materials: RenderMaterials = Field(default_factory=RenderMaterials, description="surface looks")
    raster: Raster = Field(default_factory=Raster, description="GGUI preview")
