"""The package's layout as a contract: the import layers of pyproject.toml
(import-linter) hold, and the modules that moved into the layers' folders still import
under their old names, with a DeprecationWarning."""
import importlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import icemelt

ROOT = Path(__file__).resolve().parents[2]


def test_import_layers_hold():
    """``lint-imports`` on this checkout: every module imports only from the layers
    below its own (function-level imports included). A broken contract names the
    import; e.g. ``import icemelt.app.run`` added to sph/air.py gives
    "icemelt.sph.air -> icemelt.app.run"."""
    pytest.importorskip("importlinter", reason="import-linter is in the test extra")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports; "
                        "sys.exit(lint_imports(no_cache=True, no_logo=True))"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "1 kept, 0 broken" in r.stdout, r.stdout[-2000:]


def _cycles(graph):
    """The strongly connected groups of more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]; counter[0] += 1
        stack.append(root); on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]; counter[0] += 1
                    stack.append(w); on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                group = []
                while True:
                    w = stack.pop(); on.discard(w); group.append(w)
                    if w == v:
                        break
                if len(group) > 1:
                    out.append(sorted(group))
    return out


def test_no_import_loops_between_modules():
    """No module imports itself back through others (function-level imports included);
    e.g. usd.py and vtk_series.py importing ExportError back from interop.py, which
    imports them, was such a loop."""
    grimp = pytest.importorskip("grimp", reason="grimp comes with import-linter")
    g = grimp.build_graph("icemelt", include_external_packages=False, cache_dir=None)
    graph = {m: set(g.find_modules_directly_imported_by(m)) for m in g.modules}
    assert _cycles(graph) == []
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("old", sorted(icemelt.MOVED))
def test_moved_module_imports_under_its_old_name(old):
    new = importlib.import_module(f"icemelt.{icemelt.MOVED[old]}")
    sys.modules.pop(f"icemelt.{old}", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = importlib.import_module(f"icemelt.{old}")
    assert mod is new
    assert any(issubclass(w.category, DeprecationWarning) and f"icemelt.{old} moved to" in str(w.message)
               for w in caught), [str(w.message) for w in caught]


def test_no_module_left_at_the_top_level_but_the_runtime():
    loose = sorted(p.stem for p in (ROOT / "icemelt").glob("*.py"))
    assert loose == ["__init__", "__main__", "runtime"], loose
