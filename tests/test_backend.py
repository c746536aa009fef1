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
