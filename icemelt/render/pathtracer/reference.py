"""The reference scenes for timing and checking the path tracer against another
renderer (sphere, cube, sphere_water, cube_water, furnace).

Each is given once, in Mitsuba's y-up coordinates as the written reference has
them, as a list of :class:`Shape` and the light and camera values; :func:`render_settings`
and :func:`meshes` turn one into icemelt's z-up inputs, mapping (x, y, z) to
(x, -z, y) (a quarter turn about x). Both renderers get the same triangle meshes
for the ice and water, so their pictures can be compared pixel for pixel.

Scene definitions: a sky of constant radiance 1, a directional sun of irradiance 3
travelling along normalize(-0.4, -1, -0.5), a diffuse ground of albedo 0.5 (a 200 m
square; icemelt may use its analytic plane instead), smooth dielectrics with IOR 1.31 (ice) and 1.33 (water)
and no absorption, each 1 mm above what is below it, a 40 degree horizontal field of
view at 960 x 540 from (0, 1.4, 4.5) towards (0, 0.75, 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np
import trimesh

SCENES = ("sphere", "cube", "sphere_water", "cube_water", "furnace")
EYE = (0.0, 1.4, 4.5)
TARGET = (0.0, 0.75, 0.0)
FOV_X = 40.0  # degrees, horizontal
RESOLUTION = (960, 540)
SUN_TRAVEL = (-0.4, -1.0, -0.5)  # direction the sunlight travels, normalised below
SUN_IRRADIANCE = 3.0
SKY = 1.0
GROUND_ALBEDO = 0.5
GROUND_HALF = 100.0  # m
IOR = {"ice": 1.31, "water": 1.33}
MAX_BOUNCES = 11  # Mitsuba max_depth 12 counts vertices
SLAB = ((-1.5, 0.001, -1.5), (1.5, 0.101, 1.5))
GAP = 0.001  # m between a dielectric and what is below it
SPHERE_SUBDIVISIONS = 5  # icosphere, 20 480 triangles


@dataclass(frozen=True)
class Shape:
    """One object: ``kind`` ice, water, diffuse (albedo 1 for the furnace, 0.5 for the
    ground) or ground; ``mesh`` a trimesh.Trimesh in Mitsuba (y-up) coordinates;
    ``smooth`` whether shading uses interpolated vertex normals."""

    name: str
    kind: str
    mesh: object
    smooth: bool


def to_z_up(p) -> np.ndarray:
    """(x, y, z) y-up to icemelt's (x, -z, y)."""
    p = np.asarray(p, np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def _sphere(radius: float, centre):

    m = trimesh.creation.icosphere(SPHERE_SUBDIVISIONS, radius=radius)
    m.apply_translation(centre)
    return m


def _box(lo, hi):

    m = trimesh.creation.box(np.subtract(hi, lo))
    m.apply_translation(np.add(lo, hi) / 2.0)
    return m


def _ground():

    h = GROUND_HALF
    v = np.array([[-h, 0.0, -h], [h, 0.0, -h], [h, 0.0, h], [-h, 0.0, h]])
    return trimesh.Trimesh(v, np.array([[0, 2, 1], [0, 3, 2]]), process=False)  # faces +y


def shapes(name: str) -> List[Shape]:
    """The objects of reference scene ``name`` (y-up)."""
    if name not in SCENES:
        raise ValueError(f"unknown reference scene {name!r}; choose {', '.join(SCENES)}")
    if name == "furnace":
        return [Shape("sphere", "diffuse", _sphere(0.5, (0.0, 0.0, 0.0)), True)]
    out = [Shape("ground", "ground", _ground(), False)]
    base = GAP
    if name.endswith("_water"):
        out.append(Shape("slab", "water", _box(*SLAB), False))
        base = SLAB[1][1] + GAP
    if name.startswith("sphere"):
        out.append(Shape("ice", "ice", _sphere(0.5, (0.0, base + 0.5, 0.0)), True))
    else:
        out.append(Shape("ice", "ice", _box((-0.4, base, -0.4), (0.4, base + 0.8, 0.4)), False))
    return out


def fov_y(resolution: Sequence[int] = RESOLUTION) -> float:
    """Vertical field of view (degrees) of the 40 degree horizontal one."""
    w, h = resolution
    return math.degrees(2.0 * math.atan(math.tan(math.radians(FOV_X) / 2.0) * h / w))


def render_settings(name: str, resolution: Sequence[int] = RESOLUTION, spp: int = 64,
                    plane: bool = True) -> dict:
    """icemelt's ``render`` section (a dict for Render.model_validate) of scene ``name``.

    ``plane``: the ground is icemelt's analytic plane z = 0 (as in its own scenes)
    rather than the 200 m square; pictures then differ in the strip between the
    horizon and the square's far edge (:func:`far_edge_row`)."""
    furnace = name == "furnace"
    sun = to_z_up(-np.asarray(SUN_TRAVEL)) / np.linalg.norm(SUN_TRAVEL)
    return {
        "resolution": list(resolution), "spp": int(spp), "max_depth": MAX_BOUNCES,
        "camera": {"position": to_z_up(EYE).tolist(), "look_at": to_z_up(TARGET).tolist(),
                   "up": [0.0, 0.0, 1.0], "fov": fov_y(resolution)},
        "sky": {"type": "uniform", "color": [SKY] * 3},
        "sun": {"intensity": 0.0 if furnace else SUN_IRRADIANCE, "color": [1.0, 1.0, 1.0],
                "direction": sun.tolist(), "angular_size": 0.53},
        "ground": {"enabled": plane and not furnace, "height": 0.0,
                   "albedo": [GROUND_ALBEDO] * 3, "glossy": 0.0},
        "materials": {
            "ice": {"ior": IOR["ice"], "absorption": [0.0, 0.0, 0.0]},
            "water": {"ior": IOR["water"], "absorption": [0.0, 0.0, 0.0]},
            "solid": {"diffuse": [1.0 if furnace else GROUND_ALBEDO] * 3, "glossy": [0.0] * 3}},
        "transparent_shadows": False, "denoise": False, "tone_mapping": "aces",
    }


def meshes(name: str, plane: bool = True) -> List[Tuple[object, str]]:
    """(trimesh.Trimesh in z-up metres, icemelt kind) pairs for PathTracer.set_meshes.

    The ground and the furnace sphere are icemelt ``solid`` objects (the scene's
    solid material is set to their albedo by :func:`render_settings`)."""

    out = []
    for s in shapes(name):
        if plane and s.kind == "ground":
            continue
        m = s.mesh.copy()
        v = to_z_up(m.vertices)
        mz = trimesh.Trimesh(v, np.asarray(m.faces), process=False)
        if s.smooth:
            mz.vertex_normals = to_z_up(m.vertex_normals)
        out.append((mz, s.kind if s.kind in IOR else "solid"))
    return out


def bounds(name: str) -> Tuple[np.ndarray, np.ndarray]:
    """A (lo, hi) box (z-up, m) around the objects other than the ground (sets the ray offset)."""
    pts = np.concatenate([to_z_up(s.mesh.vertices) for s in shapes(name) if s.kind != "ground"])
    return pts.min(axis=0), pts.max(axis=0)


def far_edge_row(resolution: Sequence[int] = RESOLUTION) -> int:
    """First pixel row (from the top) below the 200 m ground square's far edge: the
    rows from here down show the same thing with the plane and with the square."""
    w, h = resolution
    eye, target = np.asarray(EYE), np.asarray(TARGET)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    p = np.array([0.0, 0.0, -GROUND_HALF]) - eye
    tan_y = math.tan(math.radians(fov_y(resolution)) / 2.0)
    y_ndc = (p @ up) / (p @ fwd) / tan_y  # +1 top, -1 bottom
    return int(math.ceil((1.0 - y_ndc) / 2.0 * h)) + 1


def image_stats(img: np.ndarray, block: int = 4) -> Dict[str, float]:
    """Mean over pixels and channels, the mean below :func:`far_edge_row`, and the
    block-averaged image for RMSE (block x block)."""
    row = far_edge_row((img.shape[1], img.shape[0]))
    h, w = img.shape[0] // block * block, img.shape[1] // block * block
    blocks = img[:h, :w].reshape(h // block, block, w // block, block, -1).mean(axis=(1, 3))
    return {"mean": float(img.mean(dtype=np.float64)),
            "mean_below": float(img[row:].mean(dtype=np.float64)), "blocks": blocks,
            "block_row": row // block + 1}
