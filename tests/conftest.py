"""Test configuration: ``--arch`` (default cpu) and one Taichi runtime per precision.

Taichi can hold one runtime at a time, so tests that take the ``precision`` fixture are
sorted by precision; the runtime is torn down after every test
(so that the kernel cache is written, :func:`_write_kernel_cache`) and initialised by the next.
"""
import pytest

import taichi_mps as tm
from taichi_mps import backend


def pytest_addoption(parser):
    parser.addoption("--arch", default="cpu", choices=list(backend.ARCHS),
                     help="Taichi arch the tests run on (default: cpu)")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long validation runs, deselected by default")


def pytest_collection_modifyitems(config, items):
    def key(item):
        cs = getattr(item, "callspec", None)
        prec = cs.params.get("precision", "f64") if cs else "f64"
        return 0 if prec == "f64" else 1

    items.sort(key=key)  # stable: file order is kept within each precision


def use_backend(arch: str, precision: str):
    cur = backend.current() if backend.is_initialised() else None
    if cur and cur["arch"] == arch and cur["precision"] == precision:
        return cur
    backend.reset()
    try:
        return tm.init(arch=arch, precision=precision)
    except backend.UnsupportedBackend as exc:  # a SPIR-V backend: refused by design
        pytest.skip(str(exc))


@pytest.fixture(params=["f64", "f32"])
def precision(request):
    use_backend(request.config.getoption("--arch"), request.param)
    return request.param


@pytest.fixture
def f64(request):
    """For tests whose references need double precision."""
    use_backend(request.config.getoption("--arch"), "f64")
    return "f64"


@pytest.fixture(autouse=True)
def _write_kernel_cache():
    """Taichi writes its offline kernel cache only when the runtime is torn down: resetting
    after each test (its simulations released) lets the later tests, and the other xdist
    worker, load the kernels they share instead of compiling them again.  The next test's
    backend fixture initialises Taichi again."""
    yield
    if backend.is_initialised():
        backend.reset()
