"""Backend selection: the one place the library calls ``ti.init``.

Precision is chosen once, here: ``ti.init(default_fp=...)`` makes the Python ``float``
annotation and every float literal in Taichi scope follow it, so physics code writes
``float`` and never names ``ti.f32``/``ti.f64``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import taichi as ti

from .errors import InputError

ARCHS = ("cpu", "cuda", "vulkan", "metal", "gpu")
PRECISIONS = ("f32", "f64")
# Taichi's SPIR-V ("gfx") backends compute some of this solver's kernels wrongly, silently,
# measured here on Vulkan (lavapipe) with Taichi 1.7.4:
# * an f64 field placed beside 4-byte ones is read and written one slot off and overwrites its
#   neighbour: the tree is packed without aligning 8-byte elements and the element index is the
#   byte offset shifted right (taichi-dev/taichi#8803, #8133); loading ParticleState.kind
#   changed every other x component by up to 5e-7;
# * an atomic inside a loop of runtime length, itself inside a parallel loop, loses updates
#   (2 x 4 atomic adds to one address gave 4, 1000 x 3 gave 2,896): the raster renderer's frames
#   came out blank and the mesh sampler's distance field uses the same pattern.
# CUDA compiles through LLVM as the CPU does, where both come out right (not yet run on a GPU here).
GFX_ARCHS = ("vulkan", "metal", "opengl", "gles", "dx11", "dx12")

_current = None  # the dict returned by init()
_generation = 0
_before_reset = []  # callables run before ti.reset (e.g. closing the GGUI window)


def on_reset(fn):
    """Register ``fn`` to run before :func:`reset` tears the Taichi runtime down."""
    if fn not in _before_reset:
        _before_reset.append(fn)


class BackendError(RuntimeError):
    """Raised when Taichi is (or would be) initialised inconsistently."""


class UnsupportedBackend(InputError, ValueError):
    """An arch this Taichi cannot run the solver on correctly (a SPIR-V backend)."""


def check_supported(device_arch: str, requested: str | None = None) -> None:
    """Raise :class:`UnsupportedBackend` for a SPIR-V backend (``GFX_ARCHS``: the reasons are
    measured above); ``requested`` is the ``--arch`` asked for, when it differs."""
    if device_arch in GFX_ARCHS:
        how = f"--arch {requested} resolved to {device_arch}" if requested and requested != device_arch \
            else f"--arch {device_arch}"
        raise UnsupportedBackend(
            f"{how}: Taichi {ti.__version__[0]}.{ti.__version__[1]}'s SPIR-V backends (vulkan, metal, opengl) "
            f"compute some of this solver's kernels wrongly without an error (f64 fields beside 4-byte ones "
            f"overwrite each other, taichi-dev/taichi#8803; atomics inside loops of runtime length lose "
            f"updates); use --arch cpu, or cuda on an NVIDIA GPU")


# Taichi takes its kernel cache with an exclusive lock file and, while one exists, neither reads
# nor writes the cache (every kernel compiles again).  A process killed while it held the lock
# (SIGKILL, out of memory) leaves the file for good; a dump holds it for seconds, so an older
# one is stale.
STALE_LOCK_S = 600.0


def _cache_dir() -> str:
    base = os.environ.get("TAICHI_MPS_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "taichi_mps"
    )
    path = os.path.join(base, "ticache")
    os.makedirs(path, exist_ok=True)
    lock = os.path.join(path, "ticache.lock")
    try:
        if time.time() - os.path.getmtime(lock) > STALE_LOCK_S:
            os.remove(lock)
    except OSError:
        pass  # no lock, or another process removed it first
    return path


def init(arch: str = "cpu", precision: str = "f64", quiet: bool = False, **ti_kwargs) -> dict:
    """Initialise Taichi for taichi_mps.

    ``arch`` is one of ``cpu, cuda, vulkan, metal, gpu``; ``precision`` ``f32`` or ``f64``.
    ``quiet`` silences Taichi's start-up line and its warnings.  Extra keyword arguments go to ``ti.init``.  A second call with the same arch and
    precision is a no-op; a call with different ones raises :class:`BackendError`, because
    a new ``ti.init`` would silently invalidate every field of every live simulation.
    Returns a dict describing the backend.  A SPIR-V backend (Vulkan, Metal, OpenGL;
    ``arch="gpu"`` may resolve to one) raises :class:`UnsupportedBackend`, leaving Taichi
    uninitialised (:func:`check_supported`).
    """
    global _current
    if arch not in ARCHS:
        raise ValueError(f"arch = {arch!r}: expected one of {', '.join(ARCHS)}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision = {precision!r}: expected one of {', '.join(PRECISIONS)}")
    if _current is not None:
        if _current["arch"] == arch and _current["precision"] == precision:
            return dict(_current)
        raise BackendError(
            f"taichi_mps is already initialised with arch={_current['arch']}, "
            f"precision={_current['precision']}; cannot re-initialise with arch={arch}, "
            f"precision={precision} in the same process"
        )
    if _taichi_already_initialised():
        raise BackendError(
            "Taichi was initialised outside taichi_mps.init(); call taichi_mps.init() "
            "instead of ti.init() so that arch and precision are known"
        )
    # No network here and none needed: skip Taichi's version check.
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    kwargs = dict(
        # gpu: CUDA where there is one (the SPIR-V backends are refused, check_supported), else the CPU
        arch=ti.cuda if arch == "gpu" else getattr(ti, arch),
        default_fp=ti.f64 if precision == "f64" else ti.f32,
        default_ip=ti.i32,
        # Results are compared against exact references: no reassociation or
        # approximate reciprocals unless the caller asks for them.
        fast_math=False,
        offline_cache=True,
        offline_cache_file_path=_cache_dir(),
        log_level=ti.WARN,
    )
    if quiet:
        # Taichi's own warnings (e.g. a busy offline-cache lock while other runs compile) are
        # not the run's: quiet keeps its errors only
        kwargs["log_level"] = ti.ERROR
    kwargs.update(ti_kwargs)
    _quiet_init(kwargs, quiet)
    device_arch = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    if arch == "gpu" and device_arch != "cuda" and device_arch not in ("x64", "arm64"):
        ti.reset()
        kwargs["arch"] = ti.cpu
        _quiet_init(kwargs, quiet)
        device_arch = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    try:
        check_supported(device_arch, arch)
        if arch not in ("cpu", "gpu") and device_arch != arch:
            # Taichi falls back to the CPU silently when the backend asked for is missing
            raise UnsupportedBackend(f"--arch {arch}: no {arch.upper()} device or driver found here (Taichi "
                                     f"found {device_arch}); use --arch cpu, or --arch gpu for any GPU "
                                     f"with the CPU as the fallback")
    except UnsupportedBackend:
        ti.reset()  # leave Taichi uninitialised, so that another init may follow
        raise
    _current = {
        "arch": arch,
        "precision": precision,
        "device_arch": device_arch,
        "taichi_version": ".".join(str(v) for v in ti.__version__),
        # --arch gpu found no GPU and runs on the CPU: the run says so (terminal, summary.json)
        "fallback": (f"--arch gpu found no GPU: running on the CPU ({device_arch})"
                     if arch == "gpu" and device_arch in ("x64", "arm64") else ""),
    }
    return dict(_current)


def _quiet_init(kwargs, quiet):
    if quiet:
        # ti.init prints "[Taichi] Starting on arch=..." with a plain print
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):
            ti.init(**kwargs)
    else:
        ti.init(**kwargs)


def _taichi_already_initialised() -> bool:
    return ti.lang.impl.get_runtime().prog is not None


def reset() -> None:
    """Tear Taichi down so that :func:`init` may choose another arch or precision.

    Every field of every live object becomes invalid: meant for test suites and notebooks
    that compare precisions in one process, never for use while simulations are alive.
    """
    global _current, _generation
    for fn in list(_before_reset):
        fn()
    if _current is not None or _taichi_already_initialised():
        ti.reset()
    _current = None
    _generation += 1


def generation() -> int:
    """Increases at every :func:`reset`; caches of fields key on it."""
    return _generation


def current() -> dict:
    """The backend chosen by :func:`init`; raises if :func:`init` has not run."""
    if _current is None:
        raise BackendError("taichi_mps.init(arch=..., precision=...) must be called first")
    return dict(_current)


def is_initialised() -> bool:
    return _current is not None


def serial_cheap_loops() -> bool:
    """Whether loops with a few operations per particle run serially: on the CPU backend, where
    dispatching a parallel task costs ~20-35 us (an empty parallel loop over 600 entries 66 us
    against 33 us serial, BENCHMARKS.md entry 18) -- more than such a loop's work below ~10^5
    particles.  Loops over neighbours are serial only below SERIAL_BELOW (:func:`serial_loops`)."""
    return current()["device_arch"] in ("x64", "arm64")


# particles below which every loop runs serially on the CPU: the whole step was faster serial
# at 584 to 6,792 particles and slower at 23,552 and 28,136 (BENCHMARKS.md entry 21)
SERIAL_BELOW = 10000


def serial_loops(n: int) -> bool:
    """Whether every loop over ``n`` particles runs serially: on the CPU backend below
    ``SERIAL_BELOW`` particles, where dispatching a parallel task to the thread pool costs
    more than the neighbour work it shares."""
    return serial_cheap_loops() and n < SERIAL_BELOW


def np_real():
    """The numpy dtype matching the chosen precision."""
    return np.float64 if current()["precision"] == "f64" else np.float32


def dtype_for(purpose: str):
    """Taichi dtype of non-physics buffers: ``"vertex"`` is f32 (GGUI's vertex buffers
    are f32 whatever the simulation precision); ``"real"`` is the chosen precision."""
    if purpose == "vertex":
        return ti.f32
    if purpose == "real":
        return ti.f64 if current()["precision"] == "f64" else ti.f32
    raise ValueError(purpose)


def eps() -> float:
    """Machine epsilon of the chosen precision."""
    return float(np.finfo(np_real()).eps)


def available_memory():
    """Bytes of host memory available now (None where unknown, or on a CUDA device, whose
    own allocator reports a failure)."""
    if _current is not None and _current.get("device_arch") == "cuda":
        return None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class FieldOwner:
    """Owns one ``ti.FieldsBuilder`` tree and destroys it when released.

    Plain ``ti.field`` memory is never returned until ``ti.reset``; every object that
    allocates fields goes through this so that dropping a simulation frees its memory.
    """

    def _open_fields(self):
        self._fb = ti.FieldsBuilder()
        return self._fb

    def _close_fields(self):
        self._tree = self._fb.finalize() if not self._fb.empty else None
        self._prog = ti.lang.impl.get_runtime().prog

    def release(self):
        tree = getattr(self, "_tree", None)
        if tree is not None and ti.lang.impl.get_runtime().prog is self._prog:
            tree.destroy()
        self._tree = None

    def __del__(self):
        try:
            self.release()
        except Exception:  # interpreter shutdown: the runtime may be gone already
            pass
