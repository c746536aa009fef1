"""taichi_mps: incompressible free-surface flow by the MPS method on Taichi.

Importing this package has no side effects: call :func:`init` to choose the Taichi arch and
the floating-point precision before building anything.  ``taichi_mps.ops`` (the numpy
operator API) is loaded on first use, so importing a lower layer pulls in nothing above it.
"""
from .backend import BackendError, init
from .state import Kind

__version__ = "0.1.0"
__all__ = ["init", "BackendError", "Kind", "ops", "__version__"]


def __getattr__(name):
    if name == "ops":
        from .solver import ops

        return ops
    raise AttributeError(f"module 'taichi_mps' has no attribute {name!r}")
