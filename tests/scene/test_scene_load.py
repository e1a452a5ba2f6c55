"""Scene loading: every bad input is one SceneError line naming file and key path.

Needs no Taichi: only icemelt.scene is imported.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import typing
from pathlib import Path

import pytest
import yaml

from icemelt.scene import LoadedScene, Scene, SceneError, load_scene, resolved_yaml, scene_from_dict
from icemelt.scene import docs as scene_docs
from icemelt.scene import schema
from icemelt.scene.load import SceneYamlLoader, format_loc, resolved_scene

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
BAD = DATA / "bad_scenes"
CUBE_SCENE = DATA / "good_scenes" / "cube.yaml"

# (file in tests/data/bad_scenes, key path the message must name, words it must contain)
BAD_CASES = [
    ("empty.yaml", "", "empty file"),
    ("comments_only.yaml", "", "empty file"),
    ("syntax_error.yaml", "line 4, column 9", "YAML syntax error"),
    ("bad_indent.yaml", "line 3", "YAML syntax error"),
    ("two_documents.yaml", "line 2", "single document"),
    ("python_tag.yaml", "line 1", "could not determine a constructor"),
    ("top_list.yaml", "", "top level must be a mapping of keys, got a list"),
    ("top_scalar.yaml", "", "top level must be a mapping of keys, got text"),
    ("binary.yaml", "", "not a text file"),
    ("latin1.yaml", "", "not a text file"),
    ("spacing_string.yaml", "spacing", "expected a number, got 'abc'"),
    ("spacing_quoted_number.yaml", "spacing", "expected a number, got '0.02'"),
    ("spacing_bool.yaml", "spacing", "expected a number, got true"),
    ("spacing_negative.yaml", "spacing", "must be > 0 (got -0.01)"),
    ("spacing_zero.yaml", "spacing", "must be > 0"),
    ("spacing_nan.yaml", "spacing", "finite"),
    ("spacing_inf.yaml", "spacing", "finite"),
    ("spacing_absurd.yaml", "spacing", "must be <= 10"),
    ("spacing_vs_domain.yaml", "spacing", "quarter of the smallest domain extent"),
    ("unknown_top_key.yaml", "colour", "unknown key (allowed: name, description, domain"),
    ("unknown_nested_key.yaml", "objects[1].colour", "unknown key (allowed: name, kind, mesh"),
    ("unknown_time_key.yaml", "time.fsp", "unknown key (allowed: duration, frames, fps"),
    ("missing_mesh.yaml", "objects[0].mesh", "file not found: " + str(BAD / "no_such_mesh.obj")),
    ("mesh_is_dir.yaml", "objects[0].mesh", "is a directory"),
    ("mesh_bad_format.yaml", "objects[0].mesh", "unsupported mesh format '.yaml'"),
    ("mesh_and_primitive.yaml", "objects[0]", "exactly one of 'mesh' or 'primitive'"),
    ("neither_mesh_nor_primitive.yaml", "objects[0]", "exactly one of 'mesh' or 'primitive'"),
    ("primitive_unknown_type.yaml", "objects[0].primitive.type", "unknown value 'cone'"),
    ("primitive_no_type.yaml", "objects[0].primitive.type", "required key missing"),
    ("sphere_negative_radius.yaml", "objects[0].primitive.radius", "must be > 0 (got -1)"),
    ("box_short_size.yaml", "objects[0].primitive.size", "expected 3 values, got 2"),
    ("kind_unknown.yaml", "objects[0].kind", "(got 'lava')"),
    ("kind_missing.yaml", "objects[0].kind", "required key missing"),
    ("scale_negative.yaml", "objects[0].scale", "must be > 0 (got -2)"),
    ("temperature_below_zero_kelvin.yaml", "objects[0].temperature", "must be >= -273.15"),
    ("domain_inverted.yaml", "domain", "must exceed"),
    ("water_block_inverted.yaml", "water_blocks[0]", "must exceed"),
    ("duplicate_key.yaml", "line 3: spacing", "duplicate key (first given on line 1)"),
    ("duplicate_nested_key.yaml", "line 4: time.fps", "duplicate key (first given on line 2)"),
    ("fps_zero.yaml", "time.fps", "must be > 0 (got 0)"),
    ("heat_time_scale_retired.yaml", "heat", "time_scale was retired"),
    ("frames_negative.yaml", "time.frames", "must be >= 1 (got -5)"),
    ("frames_fraction.yaml", "time.frames", "expected a whole number, got 2.5"),
    ("gravity_string.yaml", "gravity", "expected a list of 3 numbers, got '0 0 -9.81'"),
    ("gravity_two.yaml", "gravity", "expected 3 values, got 2"),
    ("gravity_nan.yaml", "gravity[2]", "finite"),
    ("time_scalar.yaml", "time", "expected a mapping of keys, got 5"),
    ("objects_mapping.yaml", "objects", "expected a list, got a mapping"),
    ("export_unknown.yaml", "output.export[1]", "(got 'fbx')"),
    ("density_zero.yaml", "materials.water.density", "must be > 0"),
    ("name_with_slash.yaml", "name", "plain folder name"),
    ("non_text_key.yaml", "line 2", "key 'on' is not text"),
    ("recursive_alias.yaml", "objects[0]", "refers to itself"),
    ("several_errors.yaml", "spacing", "(and 2 more errors)"),
]


def _error(path) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(path)
    return info.value


def _check_line(msg: str, file: str, key: str, words: str) -> None:
    assert "\n" not in msg and "\r" not in msg, msg
    assert msg.startswith(file + ": "), msg
    assert key in msg, msg
    assert words in msg, msg


@pytest.mark.parametrize("name,key,words", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_scene_is_one_line_naming_file_and_key(name, key, words):
    path = BAD / name
    assert path.is_file(), f"test data missing: {path}"
    err = _error(str(path))
    _check_line(str(err), str(path), key, words)
    assert err.file == str(path)


def test_bad_scene_cases_cover_every_data_file():
    listed = {c[0] for c in BAD_CASES}
    on_disk = {p.name for p in BAD.iterdir()}
    assert on_disk == listed


def test_missing_file_and_directory_as_scene(tmp_path):
    missing = tmp_path / "nope.yaml"
    _check_line(str(_error(missing)), str(missing), "", "file not found")
    folder = tmp_path / "scene.yaml"
    folder.mkdir()
    _check_line(str(_error(folder)), str(folder), "", "is a directory, not a scene file")


def test_the_file_is_named_as_the_user_wrote_it(monkeypatch):
    monkeypatch.chdir(BAD)
    err = _error("spacing_negative.yaml")
    assert str(err) == "spacing_negative.yaml: spacing: must be > 0 (got -0.01)"
    assert (err.key_path, err.line) == ("spacing", None)


def test_truncated_files_never_escape_as_raw_exceptions(tmp_path):
    text = CUBE_SCENE.read_text()
    (tmp_path / "meshes").mkdir()
    shutil.copy(DATA / "meshes" / "cube.obj", tmp_path / "meshes" / "cube.obj")
    text = text.replace("../meshes/cube.obj", "meshes/cube.obj")
    path = tmp_path / "cut.yaml"
    for end in range(0, len(text), 3):
        path.write_text(text[:end])
        try:
            load_scene(path)
        except SceneError as err:
            assert "\n" not in str(err) and str(err).startswith(str(path)), str(err)


def test_scene_from_dict_reports_source_and_path():
    with pytest.raises(SceneError) as info:
        scene_from_dict({"objects": [{"kind": "ice", "primitive": {"type": "sphere", "radius": -1}}]},
                        source="inline")
    assert str(info.value) == "inline: objects[0].primitive.radius: must be > 0 (got -1)"
    with pytest.raises(SceneError, match=r"^<dict>: top level must be a mapping"):
        scene_from_dict([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize("loc,expected", [
    (("objects", 0, "primitive", "sphere", "radius"), "objects[0].primitive.radius"),
    (("objects", 2, "scale", "constrained-float"), "objects[2].scale"),
    (("objects", 0, "scale", "tuple[float, float, float]", 1), "objects[0].scale[1]"),
    (("gravity", 2), "gravity[2]"),
    (("materials", "ice", "density"), "materials.ice.density"),
    (("objects", 1, "colour"), "objects[1].colour"),
])
def test_format_loc_drops_union_tags(loc, expected):
    assert format_loc(loc) == expected


# ----------------------------------------------------------------- good scenes


def test_minimal_scene_loads_with_defaults(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text("spacing: 0.05\n")
    loaded = load_scene(path)
    assert isinstance(loaded, LoadedScene)
    assert loaded.name == "tiny"
    assert loaded.path == path.resolve() and loaded.base_dir == tmp_path.resolve()
    s = loaded.scene
    assert s.spacing == 0.05
    assert s.gravity == (0.0, 0.0, -9.81)
    assert s.domain.lo == (0.0, 0.0, 0.0) and s.domain.hi == (1.0, 1.0, 1.0)
    assert s.time.fps == 30.0 and s.time.n_frames == 60
    assert s.materials.water.density == pytest.approx(999.84)
    assert s.materials.ice.density == pytest.approx(916.7)
    assert s.objects == [] and s.water_blocks == [] and s.output.export == ["npz"]
    assert loaded.mesh_paths() == []


@pytest.mark.parametrize("text,value", [
    ("1e-3", 1e-3), ("2E-3", 2e-3), ("5e-3", 5e-3), ("1.0e-2", 1e-2), ("1.e-2", 1e-2),
    ("+4e-3", 4e-3), (".5e-2", 5e-3), ("1.5", 1.5), ("1", 1),
])
def test_exponent_floats_are_numbers(tmp_path, text, value):
    path = tmp_path / "e.yaml"
    path.write_text(f"domain: {{hi: [10, 10, 10]}}\nspacing: {text}\n"
                    f"time: {{max_dt: 1e-3, fps: 3e1}}\n")
    s = load_scene(path).scene
    assert isinstance(s.spacing, float) and s.spacing == pytest.approx(value)
    assert s.time.max_dt == 1e-3 and s.time.fps == 30.0


def test_yaml_loader_reads_plain_exponents_as_floats():
    data = yaml.load("a: 1e-3\nb: 2E5\nc: -3e+2\nd: '1e-3'\ne: 1.5\nf: 7\n", Loader=SceneYamlLoader)
    assert data == {"a": 1e-3, "b": 2e5, "c": -300.0, "d": "1e-3", "e": 1.5, "f": 7}
    assert isinstance(data["b"], float) and isinstance(data["f"], int)
    # the plain SafeLoader is untouched
    assert yaml.safe_load("a: 1e-3") == {"a": "1e-3"}


def test_relative_mesh_resolves_against_scene_folder_not_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    loaded = load_scene(CUBE_SCENE)
    cube = (DATA / "meshes" / "cube.obj").resolve()
    assert loaded.mesh_paths() == [cube, None]
    assert loaded.resolve("../meshes/cube.obj") == cube
    assert loaded.resolve(str(cube)) == cube
    assert loaded.name == "ice_cube"
    assert loaded.scene.spacing == 1e-2 and loaded.scene.time.n_frames == 5
    # the same relative mesh from a scene_from_dict without base_dir would use the cwd
    beside_cwd = (tmp_path / "../meshes/cube.obj").resolve()
    with pytest.raises(SceneError, match=re.escape(f"file not found: {beside_cwd}")):
        scene_from_dict(yaml.load(CUBE_SCENE.read_text(), Loader=SceneYamlLoader), source="x")


def test_importing_scene_needs_no_taichi():
    code = ("import sys, icemelt.scene, icemelt.scene.docs; "
            "sys.exit('taichi' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_scene_from_dict_uses_base_dir():
    data = yaml.load(CUBE_SCENE.read_text(), Loader=SceneYamlLoader)
    loaded = scene_from_dict(data, base_dir=CUBE_SCENE.parent)
    assert loaded.mesh_paths()[0] == (DATA / "meshes" / "cube.obj").resolve()
    assert loaded.scene == load_scene(CUBE_SCENE).scene


def test_resolved_yaml_round_trips(tmp_path):
    loaded = load_scene(CUBE_SCENE)
    text = resolved_yaml(loaded)
    out = tmp_path / "elsewhere" / "scene.yaml"
    out.parent.mkdir()
    out.write_text(text)
    again = load_scene(out)
    assert again.scene == resolved_scene(loaded)
    assert again.name == "ice_cube"
    assert again.scene.objects[0].mesh == str((DATA / "meshes" / "cube.obj").resolve())
    # apart from the mesh path made absolute, nothing changed
    a, b = loaded.scene.model_dump(), again.scene.model_dump()
    a["objects"][0].pop("mesh"), b["objects"][0].pop("mesh")
    assert a == b
    # resolving is idempotent
    assert resolved_yaml(again).split("\n", 1)[1] == text.split("\n", 1)[1]


def test_resolved_yaml_fills_every_default(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text("spacing: 0.05\n")
    text = resolved_yaml(load_scene(path))
    data = yaml.load(text, Loader=SceneYamlLoader)
    assert data["name"] == "tiny"
    assert set(data) == set(Scene.model_fields)
    assert data["materials"]["air"]["heat_capacity"] == 1005.0
    back = tmp_path / "back.yaml"
    back.write_text(text)
    assert load_scene(back).scene == resolved_scene(load_scene(path))


def test_example_scene_in_docs_loads(tmp_path):
    path = tmp_path / "example.yaml"
    path.write_text(scene_docs.EXAMPLE)
    loaded = load_scene(path)
    assert loaded.name == "ice_ball" and loaded.scene.objects[0].primitive.type == "sphere"
    assert "```yaml\n" + scene_docs.EXAMPLE + "```" in scene_docs.render()


# ----------------------------------------------------------------- reference doc


def _models():
    return [m for m in vars(schema).values()
            if isinstance(m, type) and issubclass(m, schema.Strict) and m is not schema.Strict]


def test_docs_file_matches_generator():
    committed = (ROOT / "docs" / "scenes.md").read_text(encoding="utf-8")
    assert committed == scene_docs.render(), (
        "docs/scenes.md is stale: run `python -m icemelt.scene.docs > docs/scenes.md`")
    assert scene_docs.render() == scene_docs.render()


def test_docs_list_every_field_of_every_model():
    text = scene_docs.render()
    blocks = text.split("\n### ")[1:]
    for model in _models():
        mine = [b for b in blocks if b.split("\n", 1)[0].endswith(f"({model.__name__})")]
        assert mine, f"no section for {model.__name__}"
        for block in mine:
            for field in model.model_fields:
                assert re.search(rf"^\| `([^`]*\.)?{field}` \|", block, re.M), (
                    f"{model.__name__}.{field} missing from section {block.splitlines()[0]!r}")
    for path in ("objects[].primitive.radius", "materials.ice.density", "time.fps",
                 "water_blocks[].temperature", "output.export", "spacing"):
        assert f"| `{path}` |" in text


def test_docs_show_nested_defaults_and_required():
    text = scene_docs.render()
    assert "| `materials.water.density` | number > 0, <= 100000.0 | `999.84` |" in text
    assert "| `objects[].kind` | one of `ice`, `water`, `solid`, `air` | *required* |" in text


def _has_float(tp) -> bool:
    if tp is float:
        return True
    return any(_has_float(a) for a in typing.get_args(tp))


def test_every_field_is_described_and_numbers_have_units():
    for model in _models():
        for name, field in model.model_fields.items():
            assert field.description, f"{model.__name__}.{name} has no description"
            if _has_float(field.annotation):
                assert re.search(r"\([^)]+\)", field.description), (
                    f"{model.__name__}.{name}: no unit in {field.description!r}")


def test_schema_rejects_non_finite_and_bool_numbers():
    for bad in (math.nan, math.inf, True):
        with pytest.raises(SceneError):
            scene_from_dict({"time": {"max_dt": bad}})


def test_overrides_are_validated_like_the_file():
    """Command-line overrides go through the schema: a good value lands in the scene,
    a bad one is a SceneError naming the source and the key, not a silent change."""
    from icemelt.scene import with_overrides

    loaded = scene_from_dict({"domain": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]},
                              "spacing": 0.01})
    out = with_overrides(loaded, {"time.frames": 7, "output.every": None})
    assert out.scene.time.frames == 7 and loaded.scene.time.frames != 7
    assert out.scene.output.every == loaded.scene.output.every
    with pytest.raises(SceneError, match=r"^command line: time\.frames: "):
        with_overrides(loaded, {"time.frames": -3})
    with pytest.raises(SceneError, match=r"render\.mode"):
        with_overrides(loaded, {"render.mode": "fancy"})
