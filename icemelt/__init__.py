"""icemelt: particle simulation of ice melting in air and water, on Taichi.

Importing the package initialises nothing: Taichi is started by
:func:`icemelt.runtime.init`, the only place that calls ``ti.init``.
"""
import os as _os

# Taichi prints a banner on import; the library stays quiet unless asked.
_os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

__version__ = "0.1.0"

__all__ = ["__version__"]
