"""Property-based fuzzing of ``icemelt check`` (Hypothesis).

Scene documents are drawn from the schema's shape (tiny domains, coarse spacing),
valid first (objects that overlap each other, emitters with schedules among them)
and then mutated: values replaced by wrong types, out-of-range or non-finite numbers
and odd strings, keys removed, unknown keys added, schedules put out of order. A
valid scene must exit 0 (warnings allowed, such as for overlapping objects); every
other outcome must be exit 0, or exit 2 with exactly one ``icemelt: error:`` line
(next to warnings at most), never an exception or another exit code; a schedule out
of order or overlapping must be exit 2, naming ``schedule``.

The example budget is fixed and derandomized, so the test is reproducible and stays
well under a minute; the memory guard is told the machine has 64 MiB, so a mutation
that makes a scene large is refused at once instead of built.
"""
from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

import pytest
import yaml

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from icemelt.app import cli  # noqa: E402

VALID_EXAMPLES, MUTATED_EXAMPLES = 50, 300

# ------------------------------------------------------------------ valid scenes

_L = 0.24  # domain edge (m)
_pos = st.floats(0.0, _L, allow_nan=False)
_small = st.floats(0.02, 0.08, allow_nan=False)
_temp = st.floats(-30.0, 60.0, allow_nan=False)


def _vec(elem):
    return st.tuples(elem, elem, elem).map(list)


@st.composite
def _box(draw):
    lo = draw(_vec(st.floats(0.0, _L / 2, allow_nan=False)))
    size = draw(_vec(_small))
    return lo, [a + b for a, b in zip(lo, size)]


_primitive = st.one_of(
    st.builds(lambda s: {"type": "box", "size": s}, _vec(_small)),
    st.builds(lambda r: {"type": "sphere", "radius": r}, _small),
    st.builds(lambda r, h: {"type": "cylinder", "radius": r, "height": h}, _small, _small),
    st.builds(lambda r, h: {"type": "capsule", "radius": r, "height": h}, _small, _small),
)


@st.composite
def _object(draw):
    return {"kind": draw(st.sampled_from(["ice", "water", "solid", "air"])),
            "primitive": draw(_primitive), "position": draw(_vec(_pos)),
            "temperature": draw(_temp)}


@st.composite
def _water_block(draw):
    lo, hi = draw(_box())
    return {"lo": lo, "hi": hi, "temperature": draw(_temp)}


@st.composite
def _schedule(draw):
    """On intervals in time order, not overlapping (they may touch), from t >= 0."""
    t, out = draw(st.floats(0.0, 0.05)), []
    for _ in range(draw(st.integers(0, 3))):
        on = t + draw(st.sampled_from([0.0, 0.01, 0.02]))
        t = on + draw(st.floats(0.005, 0.05))
        out.append([on, t])
    return out


@st.composite
def _emitter(draw):
    if draw(st.booleans()):
        lo, hi = draw(_box())
        region = {"type": "box", "lo": lo, "hi": hi}
    else:
        region = {"type": "sphere", "center": draw(_vec(_pos)), "radius": draw(_small)}
    drive = {"temperature": draw(_temp)} if draw(st.booleans()) else {"power": 10.0}
    return {"region": region, **drive, "schedule": draw(_schedule())}


@st.composite
def _objects(draw):
    """Up to two objects, and sometimes a third of another kind on top of the first."""
    objects = draw(st.lists(_object(), max_size=2))
    if objects and draw(st.booleans()):
        other = dict(objects[0], kind=draw(st.sampled_from(["ice", "water", "solid", "air"])),
                     primitive=draw(_primitive))
        objects.append(other)
    return objects


@st.composite
def valid_scenes(draw) -> dict:
    return {
        "name": "fuzz",
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [_L, _L, _L]},
        "spacing": draw(st.sampled_from([0.04, 0.06])),
        "time": {"frames": draw(st.integers(1, 3)), "fps": 30.0},
        "objects": draw(_objects()),
        "water_blocks": draw(st.lists(_water_block(), max_size=2)),
        "emitters": draw(st.lists(_emitter(), max_size=1)),
        "air": {"enabled": draw(st.booleans())},
        "heat": {"enabled": draw(st.booleans())},
        "output": {"export": draw(st.sampled_from([["npz"], ["npz", "obj"]]))},
    }


# ------------------------------------------------------------------ mutations

ODD_STRINGS = ["", ".", "..", "../x", "/", "a/b", "\ud800", "\x00", "\x1b[31m", "n" * 300,
               "1e-3", "true", "~", "null", "ice", "box", "nan", "-inf", "0x10", "é"]
ODD_VALUES = st.one_of(
    st.none(), st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e-300, 1e300, -1e300, 2**63, 1e-7, 1e7]),
    st.sampled_from(ODD_STRINGS),
    st.lists(st.floats(-1e6, 1e6), max_size=4),
    st.builds(dict), st.builds(list), st.builds(lambda: {"type": "sphere"}),  # fresh each time
)


def _paths(doc, prefix=()):
    """Every (path to a value) in a nested dict/list document."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else []
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


def _parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


@st.composite
def mutated_scenes(draw) -> dict:
    doc = draw(valid_scenes())
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        parent, key = _parent(doc, path), path[-1]
        op = draw(st.sampled_from(["replace", "replace", "delete", "extra"]))
        if op == "replace":
            parent[key] = draw(ODD_VALUES)
        elif op == "delete":
            del parent[key]
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(["bogus", "Spacing", "radius", "type", "1"]))] = draw(ODD_VALUES)
        else:
            parent.append(draw(ODD_VALUES))
    return doc


# ------------------------------------------------------------------ the property


@st.composite
def bad_schedules(draw) -> dict:
    """A valid scene whose emitter's schedule has two intervals out of order or
    overlapping (or one starting before 0)."""
    doc = draw(valid_scenes())
    emitter = draw(_emitter())
    a = draw(st.floats(0.0, 1.0))
    b = a + draw(st.floats(0.01, 1.0))
    emitter["schedule"] = draw(st.sampled_from([
        [[b, b + 0.5], [a, b]],                 # out of order
        [[a, b], [(a + b) / 2, b + 1.0]],       # overlapping
        [[-b, a]],                              # before the run
    ]))
    doc["emitters"] = [emitter]
    return doc


def _check(doc, expect=None) -> list:
    text = yaml.safe_dump(doc, allow_unicode=False, sort_keys=False)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.yaml"
        path.write_text(text, encoding="ascii")
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(["check", str(path)])
    lines = err.getvalue().splitlines()
    errors = [ln for ln in lines if ln.startswith("icemelt: error: ")]
    others = [ln for ln in lines if not ln.startswith(("icemelt: error: ", "icemelt: WARNING: "))]
    assert rc in (0, 2), (rc, err.getvalue(), text)
    if expect is not None:
        assert rc == expect, (rc, err.getvalue(), text)
    assert not others, (err.getvalue(), text)
    assert len(errors) == (1 if rc == 2 else 0), (err.getvalue(), text)
    return errors


_SETTINGS = dict(derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                        HealthCheck.filter_too_much])


@pytest.fixture(autouse=True)
def _small_machine(monkeypatch):
    import icemelt.sim.builder

    monkeypatch.setattr(icemelt.sim.builder, "available_memory_bytes", lambda: 64 * 2**20)


@settings(max_examples=VALID_EXAMPLES, **_SETTINGS)
@given(valid_scenes())
def test_valid_scenes_check_cleanly(doc):
    _check(doc, expect=0)


@settings(max_examples=30, **_SETTINGS)
@given(bad_schedules())
def test_schedules_out_of_order_exit_2_naming_the_schedule(doc):
    errors = _check(doc, expect=2)
    assert "emitters[0].schedule" in errors[0], errors


@settings(max_examples=MUTATED_EXAMPLES, **_SETTINGS)
@given(mutated_scenes())
def test_mutated_scenes_exit_0_or_one_error_line(doc):
    _check(doc)
