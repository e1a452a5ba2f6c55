"""Scene files: strict schema (:mod:`icemelt.scene.schema`) and loading (:mod:`icemelt.scene.load`).

``load_scene(path)`` returns a :class:`LoadedScene` or raises :class:`SceneError`
with a one-line message naming the file and the key path. Importing this package
does not import Taichi.
"""
from icemelt.scene.load import (
    LoadedScene,
    SceneError,
    load_scene,
    resolved_scene,
    resolved_yaml,
    scene_from_dict,
    with_overrides,
)
from icemelt.scene.schema import Scene

__all__ = [
    "LoadedScene",
    "Scene",
    "SceneError",
    "load_scene",
    "resolved_scene",
    "resolved_yaml",
    "scene_from_dict",
    "with_overrides",
]
