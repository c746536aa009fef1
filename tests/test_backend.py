import functools
import subprocess
import sys

import pytest

import taichi_mps as tm


def test_import_has_no_side_effects():
    code = (
        "import taichi as ti, taichi_mps\n"
        "assert ti.lang.impl.get_runtime().prog is None, 'ti.init ran on import'\n"
        "assert not taichi_mps.backend.is_initialised()\n"
        "print('clean')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "clean" in out.stdout


def test_init_is_idempotent_and_refuses_a_different_precision(f64, request):
    arch = request.config.getoption("--arch")
    info = tm.init(arch=arch, precision="f64")
    assert info["precision"] == "f64"
    with pytest.raises(tm.BackendError, match="already initialised"):
        tm.init(arch=arch, precision="f32")


@pytest.mark.parametrize("kw, match", [({"arch": "tpu"}, "arch"), ({"precision": "f16"}, "precision")])
def test_init_rejects_unknown_choices(kw, match):
    with pytest.raises(ValueError, match=match):
        tm.init(**kw)


def test_init_sets_cache_and_skips_version_check():
    code = (
        "import os, taichi_mps as tm, taichi as ti\n"
        "tm.init(arch='cpu', precision='f32')\n"
        "cfg = ti.lang.impl.current_cfg()\n"
        "assert os.environ['TI_SKIP_VERSION_CHECK'] == 'ON'\n"
        "assert cfg.offline_cache_file_path.endswith('ticache'), cfg.offline_cache_file_path\n"
        "assert cfg.default_fp == ti.f32\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_a_stale_cache_lock_is_removed_and_a_live_one_kept(tmp_path, monkeypatch):
    """A kernel-cache lock left by a killed process would keep Taichi from reading or writing
    the cache for good: the cache directory drops one older than STALE_LOCK_S, and leaves a
    fresh one (a dump in progress) alone."""
    import os
    import time

    from taichi_mps import backend

    monkeypatch.setenv("TAICHI_MPS_CACHE", str(tmp_path))
    lock = tmp_path / "ticache" / "ticache.lock"
    lock.parent.mkdir()
    lock.write_text("")
    backend._cache_dir()
    assert lock.exists()
    old = time.time() - backend.STALE_LOCK_S - 60
    os.utime(lock, (old, old))
    assert backend._cache_dir() == str(lock.parent)
    assert not lock.exists()
    assert backend._cache_dir() == str(lock.parent)   # and none is no error


@functools.lru_cache(maxsize=None)
def _vulkan_available():
    code = ("import taichi as ti\nti.init(arch=ti.vulkan, log_level=ti.ERROR)\n"
            "print(str(ti.lang.impl.current_cfg().arch).split('.')[-1])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    return out.returncode == 0 and out.stdout.strip().endswith("vulkan")


@pytest.fixture
def vulkan():
    """Skips without a Vulkan device; asked only by the tests that need one, so collecting
    the suite starts no Taichi process."""
    if not _vulkan_available():
        pytest.skip("no Vulkan device (apt mesa-vulkan-drivers)")


@pytest.mark.parametrize("device_arch", ["x64", "arm64", "cuda", "vulkan", "metal", "opengl"])
def test_spirv_backends_are_refused_and_llvm_ones_are_not(device_arch):
    from taichi_mps import backend

    if device_arch in ("vulkan", "metal", "opengl"):
        with pytest.raises(tm.UnsupportedBackend, match=rf"--arch {device_arch}: .*8803.*--arch cpu, or cuda"):
            backend.check_supported(device_arch)
        with pytest.raises(tm.UnsupportedBackend, match=rf"--arch gpu resolved to {device_arch}"):
            backend.check_supported(device_arch, "gpu")
    else:
        backend.check_supported(device_arch)
        backend.check_supported(device_arch, "gpu")


def test_sweep_refuses_vulkan_before_writing(tmp_path):
    from helpers import cli

    out = cli("sweep", "hydrostatic_2d", "--arch", "vulkan", "--vary", "particles.l0=0.05", "--out", str(tmp_path / "s"))
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert "error: --arch vulkan: " in out.stderr and "use --arch cpu" in out.stderr
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_run_refuses_vulkan_with_one_message_and_nothing_written(tmp_path, precision, vulkan):
    from helpers import cli

    out = cli("hydrostatic_2d", "--arch", "vulkan", "--precision", precision, "--no-render", "--out", str(tmp_path / "o"))
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert "error: --arch vulkan: " in out.stderr
    assert not (tmp_path / "o").exists()


_LAYOUT = """
import sys, numpy as np, taichi as ti
ti.init(arch=ti.vulkan, default_fp=getattr(ti, sys.argv[1]), log_level=ti.ERROR)
n = 600
x = np.random.default_rng(5).uniform(0.1, 0.9, (n, 2))
fb = ti.FieldsBuilder()
X, V = ti.Vector.field(2, float), ti.Vector.field(2, float)
P, N, K = ti.field(float), ti.field(float), ti.field(ti.i32)
fb.dense(ti.i, n).place(X, V, P, N, K)   # ParticleState's layout
fb.finalize()
X.from_numpy(x)
K.from_numpy(np.full(n, 3, np.int32))
print(float(np.abs(X.to_numpy() - x.astype(X.to_numpy().dtype)).max()))
"""

_ATOMICS = """
import taichi as ti
ti.init(arch=ti.vulkan, log_level=ti.ERROR)
c = ti.field(ti.i32, shape=())
@ti.kernel
def count(n: ti.i32, m: ti.i32):
    for i in range(n):
        for k in range(m):   # a loop of runtime length
            ti.atomic_add(c[None], 1)
count(1000, 3)
print(c[None])
"""


def _vulkan_prints(tmp_path, code, *args):
    script = tmp_path / "case.py"  # Taichi reads a kernel's source from its file
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return float(out.stdout.strip().splitlines()[-1])


def test_the_taichi_bugs_behind_the_refusal(tmp_path, vulkan):
    """What backend.check_supported refuses Vulkan for, on this Taichi: the particle state's
    layout in f64 (writing the i32 field changes the positions; f32, all fields 4 bytes, is
    exact) and atomics in a loop of runtime length (updates lost).  If both come out right,
    this Taichi (or Vulkan driver) has the fixes: run the suite with --arch vulkan and lift
    the refusal."""
    assert _vulkan_prints(tmp_path, _LAYOUT, "f32") == 0.0
    layout_bug = _vulkan_prints(tmp_path, _LAYOUT, "f64") > 0.0
    atomics_bug = _vulkan_prints(tmp_path, _ATOMICS) != 3000
    assert layout_bug or atomics_bug, "Vulkan computes both cases right now: revisit backend.check_supported"
