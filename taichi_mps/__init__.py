"""taichi_mps: incompressible free-surface flow by the MPS method on Taichi.

Importing this package has no side effects: call :func:`init` to choose the Taichi arch and
the floating-point precision before building anything.
"""
from . import ops
from .backend import BackendError, init
from .state import Kind

__version__ = "0.1.0"
__all__ = ["init", "BackendError", "Kind", "ops", "__version__"]
