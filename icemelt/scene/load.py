"""Reading scene files: YAML text -> validated :class:`Scene`, with one-line errors.

Every bad input becomes a :class:`SceneError` whose message is one line,
``<file>: <key.path>: <what is wrong>`` (YAML-level problems also give the line),
so the command line can print it as is. Paths written in a scene (meshes) are
taken relative to the folder of the scene file, never the working directory.

The YAML dialect is PyYAML's safe subset of YAML 1.1 with two changes that spare
users surprises: ``1e-3`` (no dot, no exponent sign) is read as a number, and a
key given twice in one mapping is an error instead of silently keeping the last.
"""
from __future__ import annotations

import errno
import logging
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, List, Optional

import yaml
from pydantic import ValidationError

from icemelt import __version__
from icemelt.scene.errors import (SceneError, _child, _kind_of, _one_line, _validation_error,
                                  format_loc)  # noqa: F401  (format_loc: re-exported)
from icemelt.scene.schema import MAX_NAME, Scene
import dataclasses

log = logging.getLogger(__name__)

#: Largest scene file read, in bytes; a scene is a few kB of text.
MAX_SCENE_BYTES = 16 * 1024 * 1024
#: Mesh file suffixes accepted for ``objects[].mesh`` (read through trimesh).
MESH_SUFFIXES = (".glb", ".obj", ".off", ".ply", ".stl")

_TAG_STR = "tag:yaml.org,2002:str"
_TAG_MERGE = "tag:yaml.org,2002:merge"
_TAG_SEQ = "tag:yaml.org,2002:seq"


@dataclass(frozen=True)
class LoadedScene:
    """A validated scene and where it came from.

    ``path`` is the absolute path of the YAML file, ``base_dir`` its folder (mesh
    paths resolve against it), ``name`` is ``scene.name`` or the file stem.
    """

    scene: Scene
    path: Path
    base_dir: Path
    name: str

    def resolve(self, rel: str) -> Path:
        """Absolute path for a path written in the scene (relative to ``base_dir``);
        raises OSError (ELOOP) for a symbolic link that leads to itself."""
        p = Path(rel).expanduser()
        try:
            return (p if p.is_absolute() else self.base_dir / p).resolve()
        except RuntimeError as e:  # Path.resolve raises RuntimeError on loops before 3.13
            raise OSError(errno.ELOOP, "symbolic link loop", str(p)) from e

    def mesh_paths(self) -> List[Optional[Path]]:
        """Resolved mesh path per object, in order; None for primitives."""
        return [None if o.mesh is None else self.resolve(o.mesh) for o in self.scene.objects]


# --------------------------------------------------------------------------- YAML


class SceneYamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-3``, ``2E5`` and ``1.0e3`` as floats.

    PyYAML follows YAML 1.1, where a float needs a dot and a signed exponent, so
    ``1e-3`` would otherwise arrive as the string ``'1e-3'``.
    """


SceneYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+"
               r"|[-+]?\.[0-9][0-9_]*[eE][-+]?[0-9]+)$"),
    list("-+0123456789."),
)


def _parse_yaml(text: str, file: str) -> Any:
    loader = SceneYamlLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, file, "", set(), set())
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _check_nodes(node: yaml.Node, file: str, path: str, active: set, done: set) -> None:
    """Reject duplicate keys, non-text keys and self-referencing aliases."""
    if id(node) in active:
        raise SceneError(file, path, "refers to itself through a YAML alias",
                         line=node.start_mark.line + 1)
    if id(node) in done:  # an alias to an already checked node
        return
    active.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen = {}
        for key_node, value_node in node.value:
            line = key_node.start_mark.line + 1
            if key_node.tag == _TAG_MERGE:
                _check_nodes(value_node, file, path, active, done)
                continue
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag != _TAG_STR:
                shown = key_node.value if isinstance(key_node, yaml.ScalarNode) else "a list or mapping"
                raise SceneError(file, path, f"key {shown!r} is not text (YAML reads it as "
                                 f"{key_node.tag.rsplit(':', 1)[-1]}); quote it", line=line)
            key = key_node.value
            if key in seen:
                raise SceneError(file, _child(path, key),
                                 f"duplicate key (first given on line {seen[key]})", line=line)
            seen[key] = line
            _check_nodes(value_node, file, _child(path, key), active, done)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_nodes(item, file, _child(path, i), active, done)
    active.discard(id(node))
    done.add(id(node))


def _yaml_error(err: yaml.YAMLError, file: str) -> SceneError:
    if isinstance(err, yaml.reader.ReaderError):
        return SceneError(file, "", f"not a text file (binary or not UTF-8): "
                          f"unacceptable character #x{err.character:04x}")
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        what = "YAML error" if isinstance(err, yaml.constructor.ConstructorError) else "YAML syntax error"
        problem = err.problem or err.context or "invalid YAML"
        if err.context and problem.startswith("but "):  # "but found another document"
            problem = f"{err.context}, {problem}"
        if mark is None:
            return SceneError(file, "", f"{what}: {problem}")
        return SceneError(file, "", f"{what}: {problem}", line=mark.line + 1, column=mark.column + 1)
    return SceneError(file, "", f"YAML error: {err}")


def _read_text(path: Path, file: str) -> str:
    try:
        st = path.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise SceneError(file, "", "file not found") from None
    except OSError as e:
        raise SceneError(file, "", f"cannot read file: {e.strerror or e}") from None
    if stat.S_ISDIR(st.st_mode):
        raise SceneError(file, "", "is a directory, not a scene file")
    if not stat.S_ISREG(st.st_mode):
        raise SceneError(file, "", "not a regular file")
    if st.st_size > MAX_SCENE_BYTES:
        raise SceneError(file, "", f"file too large for a scene ({st.st_size} bytes, "
                                   f"at most {MAX_SCENE_BYTES})")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(file, "", f"cannot read file: {e.strerror or e}") from None
    if not data.strip():
        raise SceneError(file, "", "empty file")
    if b"\x00" in data:
        raise SceneError(file, "", "not a text file (binary or not UTF-8)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise SceneError(file, "", "not a text file (binary or not UTF-8)") from None


def _check_meshes(loaded: LoadedScene, file: str) -> None:
    for i, obj in enumerate(loaded.scene.objects):
        if obj.mesh is None:
            continue
        key = f"objects[{i}].mesh"
        try:
            p = loaded.resolve(obj.mesh)
            p.stat()
        except FileNotFoundError:
            pass  # reported below, with the resolved path
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise SceneError(file, key, f"is a symbolic link that leads back to itself "
                                            f"(a link loop): {obj.mesh}") from None
            raise SceneError(file, key, f"cannot be read: {e.strerror or e}: {obj.mesh}") from None
        if p.is_dir():
            raise SceneError(file, key, f"is a directory, not a mesh file: {p}")
        if not p.exists():
            raise SceneError(file, key, f"file not found: {p}")
        if not p.is_file():
            raise SceneError(file, key, f"not a regular file: {p}")
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise SceneError(file, key, f"unsupported mesh format {p.suffix or '(none)'!r} "
                                        f"(supported: {', '.join(MESH_SUFFIXES)}): {p}")


def plain_name(stem: str) -> str:
    """A file stem made a valid ``scene.name`` (the run folder's name): characters that
    are not printable or are path separators become ``_``, leading and trailing dots
    and spaces go, at most MAX_NAME characters; ``scene`` when nothing is left
    (``..yaml`` has the stem ``.``)."""
    text = "".join(c if c.isprintable() and c not in "/\\" else "_" for c in stem)
    text = text.strip(" .")[:MAX_NAME].strip(" .")
    return text or "scene"


def _build(data: Any, file: str, path: Path, base_dir: Path, stem: str) -> LoadedScene:
    if not isinstance(data, dict):
        raise SceneError(file, "", f"top level must be a mapping of keys, got {_kind_of(data)}")
    try:
        scene = Scene.model_validate(data)
    except ValidationError as e:
        raise _validation_error(e, file) from e
    except RecursionError:
        raise SceneError(file, "", "nested too deeply") from None
    loaded = LoadedScene(scene=scene, path=path, base_dir=base_dir,
                         name=scene.name or plain_name(stem))
    _check_meshes(loaded, file)
    return loaded


def load_scene(path: "str | os.PathLike[str]") -> LoadedScene:
    """Read, parse and validate a scene file; raise :class:`SceneError` on bad input."""
    file = os.fspath(path)
    p = Path(file).expanduser()
    text = _read_text(p, file)
    try:
        data = _parse_yaml(text, file)
    except yaml.YAMLError as e:
        raise _yaml_error(e, file) from e
    except RecursionError:
        raise SceneError(file, "", "nested too deeply") from None
    if data is None:
        raise SceneError(file, "", "empty file (only comments)")
    abs_path = p.resolve()
    loaded = _build(data, file, abs_path, abs_path.parent, abs_path.stem)
    log.debug("loaded scene %r from %s (%d objects, %d water blocks)", loaded.name, abs_path,
              len(loaded.scene.objects), len(loaded.scene.water_blocks))
    return loaded


def scene_from_dict(data: dict, *, source: str = "<dict>",
                    base_dir: Optional[Path] = None) -> LoadedScene:
    """Validate an already parsed scene; ``source`` names it in error messages.

    Mesh paths resolve against ``base_dir`` (default: the working directory). When
    ``source`` is a file name, ``path`` and the default name come from it; otherwise
    ``path`` is ``base_dir/scene.yaml`` and the default name is ``scene``.
    """
    base = Path(base_dir if base_dir is not None else Path.cwd()).expanduser().resolve()
    if source.startswith("<"):
        path, stem = base / "scene.yaml", "scene"
    else:
        path = (base / Path(source).expanduser()).resolve()
        stem = path.stem
    return _build(data, source, path, base, stem)


def with_overrides(loaded: LoadedScene, updates: dict, *, source: str = "command line") -> LoadedScene:
    """``loaded`` with ``updates`` ({"section.key": value}) written into its scene and the
    result validated like the file; raises :class:`SceneError` naming ``source`` and the
    key (e.g. ``command line: time.frames: ...``). None values are left out."""

    updates = {k: v for k, v in updates.items() if v is not None}
    if not updates:
        return loaded
    data = loaded.scene.model_dump()
    for key, value in updates.items():
        section, name = key.split(".")
        data[section][name] = value
    try:
        scene = Scene.model_validate(data)
    except ValidationError as e:
        raise _validation_error(e, source) from e
    return dataclasses.replace(loaded, scene=scene)


class _ResolvedDumper(yaml.SafeDumper):
    """Block mappings, short lists of numbers on one line, no anchors."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flat = all(not isinstance(v, (dict, list)) for v in data)
    return dumper.represent_sequence(_TAG_SEQ, data, flow_style=flat)


_ResolvedDumper.add_representer(list, _represent_list)


def resolved_scene(loaded: LoadedScene) -> Scene:
    """The scene with its name filled in and every mesh path made absolute."""
    data = loaded.scene.model_dump()
    data["name"] = loaded.name
    for obj, mesh in zip(data["objects"], loaded.mesh_paths()):
        if mesh is not None:
            obj["mesh"] = str(mesh)
    return Scene.model_validate(data)


def resolved_yaml(loaded: LoadedScene) -> str:
    """The fully-resolved scene as YAML text: defaults filled, mesh paths absolute.

    :func:`load_scene` reads it back to ``resolved_scene(loaded)`` from any folder.
    """
    body = yaml.dump(resolved_scene(loaded).model_dump(mode="json"), Dumper=_ResolvedDumper,
                     sort_keys=False, allow_unicode=True, default_flow_style=False, width=100)
    return (f"# Fully-resolved scene written by icemelt {__version__} from "
            f"{_one_line(str(loaded.path))}\n"
            f"# (every default filled in, mesh paths absolute).\n{body}")
