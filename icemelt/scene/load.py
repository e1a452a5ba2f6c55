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

import logging
import os
import re
import stat
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, List, Optional, Tuple

import yaml
from pydantic import BaseModel, ValidationError

from icemelt import __version__
from icemelt.scene.schema import Scene

log = logging.getLogger(__name__)

#: Largest scene file read, in bytes; a scene is a few kB of text.
MAX_SCENE_BYTES = 16 * 1024 * 1024
#: Mesh file suffixes accepted for ``objects[].mesh`` (read through trimesh).
MESH_SUFFIXES = (".glb", ".obj", ".off", ".ply", ".stl")

_TAG_STR = "tag:yaml.org,2002:str"
_TAG_MERGE = "tag:yaml.org,2002:merge"
_TAG_SEQ = "tag:yaml.org,2002:seq"


class SceneError(Exception):
    """One-line, user-facing message: '<file>: <key.path>: <what is wrong>'.

    Attributes: ``file`` (as the user named it), ``key_path`` (dotted, ``[i]`` for
    list items; empty when the whole file is at fault), ``problem``, and ``line`` /
    ``column`` (1-based, or None) for errors found while reading the YAML.
    """

    def __init__(self, file: str, key_path: str, problem: str, *,
                 line: Optional[int] = None, column: Optional[int] = None):
        self.file = _one_line(file)
        self.key_path = _one_line(key_path)
        self.problem = _one_line(problem)
        self.line = line
        self.column = column
        parts = [self.file]
        if line is not None:
            parts.append(f"line {line}" + (f", column {column}" if column is not None else ""))
        if self.key_path:
            parts.append(self.key_path)
        parts.append(self.problem)
        super().__init__(": ".join(parts))


def _one_line(text: str) -> str:
    return re.sub(r"[\x00-\x1f\x7f]+", " ", str(text)).strip()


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
        """Absolute path for a path written in the scene (relative to ``base_dir``)."""
        p = Path(rel).expanduser()
        return (p if p.is_absolute() else self.base_dir / p).resolve()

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


def _child(path: str, key: Any) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    key = str(key)
    seg = key if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", key) else repr(key)
    return f"{path}.{seg}" if path else seg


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


# ------------------------------------------------------------- validation errors


def _unwrap(tp: Any) -> Any:
    """Strip Annotated[...] and Optional[...] down to the type that matters."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif _is_union(tp):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _is_union(tp: Any) -> bool:
    origin = typing.get_origin(tp)
    return origin is typing.Union or (hasattr(types, "UnionType") and origin is types.UnionType)


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_member(union: Any, tag: str) -> Any:
    """The member of ``union`` that pydantic named ``tag`` in an error location."""
    for arg in typing.get_args(union):
        member = _unwrap(arg)
        if _is_model(member):
            type_field = member.model_fields.get("type")
            if type_field is not None and tag in typing.get_args(type_field.annotation):
                return member
            if tag == member.__name__:
                return member
            continue
        origin = typing.get_origin(member) or member
        name = getattr(origin, "__name__", "")
        if name and (tag == name or tag.startswith(name + "[") or tag.endswith("-" + name)):
            return member
    return None


@dataclass
class _Where:
    path: str
    parent: Optional[type]   # model in which the last key was looked up
    tp: Any                  # expected type at the location (None if unknown)
    union: Any               # the union a tag segment was dropped from, if any


def _walk_loc(loc: Tuple[Any, ...], root: type = Scene) -> _Where:
    """Follow pydantic's loc through the models; drop union/discriminator tags."""
    path, parent, tp, union = "", None, root, None
    for seg in loc:
        tp = _unwrap(tp) if tp is not None else None
        if isinstance(seg, int):
            path = _child(path, seg)
            origin = typing.get_origin(tp)
            args = typing.get_args(tp)
            if origin in (list, List) and args:
                tp = args[0]
            elif origin in (tuple, Tuple) and args:
                tp = args[0] if args[-1] is Ellipsis else (args[seg] if seg < len(args) else None)
            else:
                tp = None
            union = None
        elif _is_model(tp):
            path, parent = _child(path, seg), tp
            field = tp.model_fields.get(seg)
            tp = field.annotation if field is not None else None
            union = None
        elif tp is not None and _is_union(tp):
            union, tp = tp, _union_member(tp, seg)
        else:
            path, parent, tp, union = _child(path, seg), None, None, None
    return _Where(path, parent, _unwrap(tp) if tp is not None else None, union)


def format_loc(loc: Iterable[Any]) -> str:
    """Pydantic loc tuple -> ``objects[0].primitive.radius`` (tags dropped)."""
    return _walk_loc(tuple(loc)).path


def _show(value: Any) -> str:
    """A short YAML-like rendering of a user's value for an error message."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:37] + "...")
    if isinstance(value, (list, tuple)):
        if len(value) <= 6 and all(v is None or isinstance(v, (bool, int, float)) for v in value):
            return "[" + ", ".join(_show(v) for v in value) + "]"
        return f"a list of {len(value)} items"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _bound(x: Any) -> str:
    """A limit from the schema: ``0`` rather than ``0.0``."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return _show(x)


def _expected(tp: Any) -> str:
    """What a user should have written for type ``tp``, in words."""
    tp = _unwrap(tp) if tp is not None else None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return "a whole number"
    if tp is float:
        return "a number"
    if tp is str:
        return "text"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (tuple, Tuple) and args and args[-1] is not Ellipsis:
        return f"a list of {len(args)} numbers"
    if origin in (list, List, tuple, Tuple):
        return "a list"
    if _is_model(tp):
        return "a mapping of keys"
    if _is_union(tp):
        words = [_expected(a) for a in args if a is not type(None)]
        return " or ".join(dict.fromkeys(words))
    return "a value of another type"


_MISMATCH = {"float_type", "float_parsing", "int_type", "int_parsing", "int_from_float",
             "bool_type", "bool_parsing", "string_type", "tuple_type", "list_type",
             "model_type", "model_attributes_type", "dict_type", "literal_error"}
_BOUNDS = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="),
           "less_than": ("lt", "<"), "less_than_equal": ("le", "<=")}


def _describe(err: dict, where: _Where) -> Tuple[str, str]:
    """(key path, problem) for one pydantic error."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    loc = tuple(err["loc"])
    path = where.path
    if kind == "missing" and loc and isinstance(loc[-1], int):
        # pydantic reports a short tuple as a missing item
        short = _walk_loc(loc[:-1])
        n = len(typing.get_args(short.tp)) if short.tp is not None else loc[-1] + 1
        got = len(value) if isinstance(value, (list, tuple)) else "fewer"
        return short.path, f"expected {n} values, got {got}"
    if kind == "missing":
        return path, "required key missing"
    if kind == "extra_forbidden":
        allowed = ", ".join(where.parent.model_fields) if where.parent is not None else ""
        return path, f"unknown key (allowed: {allowed})" if allowed else "unknown key"
    if kind in _BOUNDS:
        key, op = _BOUNDS[kind]
        return path, f"must be {op} {_bound(ctx.get(key))} (got {_show(value)})"
    if kind == "finite_number":
        return path, f"must be a finite number (got {_show(value)})"
    if kind in ("too_long", "too_short"):
        n = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        return path, f"expected {n} values, got {ctx.get('actual_length')}"
    if kind == "literal_error":
        return path, f"must be {ctx.get('expected')} (got {_show(value)})"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        disc = str(ctx.get("discriminator", "'type'")).strip("'")
        tags = ", ".join(repr(t) for m in typing.get_args(where.tp or ())
                         for t in _literal_tags(m, disc))
        if kind == "union_tag_invalid":
            return _child(path, disc), f"unknown value {ctx.get('tag')!r} (allowed: {tags})"
        return _child(path, disc), f"required key missing (one of {tags})"
    if kind in _MISMATCH:
        return path, f"expected {_expected(where.tp)}, got {_show(value)}"
    if kind == "invalid_key":
        return _walk_loc(loc[:-1]).path, f"key {_show(loc[-1]) if loc else ''} is not text"
    if kind == "recursion_loop":
        return path, "refers to itself"
    msg = err.get("msg", kind)
    if kind == "value_error":
        msg = msg[len("Value error, "):] if msg.startswith("Value error, ") else msg
        if value is None or isinstance(value, (bool, int, float, str, list, tuple)):
            msg += f" (got {_show(value)})"
    return path, msg


def _literal_tags(member: Any, disc: str) -> Tuple[Any, ...]:
    member = _unwrap(member)
    if _is_model(member) and disc in member.model_fields:
        return typing.get_args(member.model_fields[disc].annotation)
    return ()


def _validation_error(exc: ValidationError, file: str) -> SceneError:
    """Report the first problem; count the others (one per key path)."""
    by_path: dict = {}
    for err in exc.errors(include_url=False):
        where = _walk_loc(tuple(err["loc"]))
        path, problem = _describe(err, where)
        by_path.setdefault(path, []).append((err, where, problem))
    reports = []
    for path, items in by_path.items():
        useful = [i for i in items if i[0]["type"] not in _MISMATCH]
        if useful:
            reports.append((path, useful[0][2]))
        elif len(items) > 1 and items[0][1].union is not None:
            # a value that fits no member of a union, e.g. scale: 'a'
            reports.append((path, f"expected {_expected(items[0][1].union)}, "
                                  f"got {_show(items[0][0].get('input'))}"))
        else:
            reports.append((path, items[0][2]))
    path, problem = reports[0]
    more = len(reports) - 1
    if more:
        problem += f" (and {more} more error{'s' if more > 1 else ''})"
    return SceneError(file, path, problem)


# ------------------------------------------------------------------ loading


def _kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "text"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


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
    for i, p in enumerate(loaded.mesh_paths()):
        if p is None:
            continue
        key = f"objects[{i}].mesh"
        if p.is_dir():
            raise SceneError(file, key, f"is a directory, not a mesh file: {p}")
        if not p.exists():
            raise SceneError(file, key, f"file not found: {p}")
        if not p.is_file():
            raise SceneError(file, key, f"not a regular file: {p}")
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise SceneError(file, key, f"unsupported mesh format {p.suffix or '(none)'!r} "
                                        f"(supported: {', '.join(MESH_SUFFIXES)}): {p}")


def _build(data: Any, file: str, path: Path, base_dir: Path, stem: str) -> LoadedScene:
    if not isinstance(data, dict):
        raise SceneError(file, "", f"top level must be a mapping of keys, got {_kind_of(data)}")
    try:
        scene = Scene.model_validate(data)
    except ValidationError as e:
        raise _validation_error(e, file) from e
    except RecursionError:
        raise SceneError(file, "", "nested too deeply") from None
    loaded = LoadedScene(scene=scene, path=path, base_dir=base_dir, name=scene.name or stem)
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
