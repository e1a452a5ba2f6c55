"""Pydantic validation errors as one-line :class:`SceneError` messages that name the
key path the user wrote (``objects[0].primitive.radius``), the value found and what
was expected (range, type, allowed words)."""
from __future__ import annotations

import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Iterable, List, Optional, Tuple

from pydantic import BaseModel, ValidationError

from icemelt.scene.schema import Scene
from icemelt.scene.schema_base import yaml_scalar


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


def _child(path: str, key: Any) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    key = str(key)
    seg = key if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", key) else repr(key)
    return f"{path}.{seg}" if path else seg


def _one_line(text: str) -> str:
    return re.sub(r"[\x00-\x1f\x7f]+", " ", str(text)).strip()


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
    scalar = yaml_scalar(value)
    if scalar is not None:
        return scalar
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:37] + "...")
    if isinstance(value, (list, tuple)):
        if len(value) <= 6 and all(v is None or isinstance(v, (bool, int, float)) for v in value):
            return "[" + ", ".join(_show(v) for v in value) + "]"
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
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
