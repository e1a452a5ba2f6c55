"""icemelt: particle simulation of ice melting in air and water, on Taichi.

Importing the package initialises nothing: Taichi is started by
:func:`icemelt.runtime.init`, the only place that calls ``ti.init``.

The layers (docs/architecture.md; enforced by the import contracts in pyproject.toml):
``app`` (command line, run loop, viewer) over ``export`` and ``render`` over ``sim``
(builder, solver) over the physics (``rigid``, ``thermal``, ``sph``) over ``io``,
``surface`` and ``geometry`` over ``core`` (particle fields, neighbours, guard, time
step) over ``scene`` (the schema) and ``runtime``. Modules that used to sit at the top
level (``icemelt.solver``, ``icemelt.state``, ``icemelt.cli``, ...) still import, with a
DeprecationWarning naming their new place (:data:`MOVED`).
"""
import importlib as _importlib
import importlib.machinery as _machinery
import os as _os
import sys as _sys
import warnings as _warnings

# Taichi prints a banner on import; the library stays quiet unless asked.
_os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

__version__ = "0.1.0"

__all__ = ["__version__", "MOVED"]

#: Old top-level module -> where it lives now (imports of the old name are redirected).
MOVED = {
    "state": "core.state", "guard": "core.guard", "neighbors": "core.neighbors",
    "candidates": "core.candidates", "timestep": "core.timestep", "timing": "core.timing",
    "builder": "sim.builder", "solver": "sim.solver", "materials": "sim.materials",
    "limits": "sim.limits", "emitters": "thermal.emitters",
    "cli": "app.cli", "cli_args": "app.cli_args", "run": "app.run", "bench": "app.bench",
    "viewer": "app.viewer", "progress": "app.progress", "interrupt": "app.interrupt",
}


class _MovedModules:
    """A meta-path finder that answers ``import icemelt.<old>`` with the module at its
    new place (the same module object), after a DeprecationWarning."""

    def find_spec(self, fullname, path=None, target=None):
        head, _, name = fullname.partition(".")
        if head != __name__ or name not in MOVED:
            return None
        return _machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        new = f"{__name__}.{MOVED[spec.name.partition('.')[2]]}"
        _warnings.warn(f"{spec.name} moved to {new}", DeprecationWarning, stacklevel=2)
        return _importlib.import_module(new)

    def exec_module(self, module):
        pass


def __getattr__(name):
    # ``from icemelt import cli`` for a moved module (the finder above does the rest)
    if name in MOVED:
        return _importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if not any(isinstance(f, _MovedModules) for f in _sys.meta_path):
    _sys.meta_path.insert(0, _MovedModules())   # before any finder that would look on disk
