"""One test per defect of the reliability round (issue 16): data loss, resume, tracebacks,
signals, memory, permissions, geometry and two solver defects."""
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import ROOT, cli, summary
from helpers import tiny as _tiny
from taichi_mps.io import checkpoint, probes_csv

RUN = """
[run]
end_time = 0.04
output_interval = 0.01
snapshot_interval = 0.01
checkpoint_interval = 0.02
"""
PROBE = """
[[probe]]
name = "p"
kind = "pressure"
position = [0.15, 0.0]
"""


def tiny(tmp_path, extra="", name="tiny.toml"):
    return _tiny(tmp_path, PROBE + extra, name=name, run=RUN)


def no_traceback(r):
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """One completed tiny run (probes, snapshots, checkpoints), copied by tests that damage it."""
    d = tmp_path_factory.mktemp("run")
    r = cli(str(tiny(d)), "--out", str(d / "o"), "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    return d / "o"


def copy_run(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


# ---- 1. --overwrite never deletes the old run before the new one is valid ----------------
@pytest.mark.parametrize("bad", [
    ["--set", "fluid.0.lo=[-0.05,0.0]"],                                                     # geometry
    ["--set", "numerics.preconditioner=ssor", "--set", "numerics.pair_weights=false"],       # settings
    ["--set", "domain.hi=[1e5,1e5]"],                                                        # grid size
    ["--renderer", "ggui", "--frame-every", "0.01"],                                         # no Vulkan
], ids=["geometry", "settings", "domain", "renderer"])
def test_overwrite_keeps_the_old_run_when_the_new_one_is_invalid(tmp_path, finished_run, bad):
    out = copy_run(finished_run, tmp_path / "o")
    before = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    r = cli(str(tiny(tmp_path)), "--out", str(out), "--overwrite", "--quiet", *bad,
            *(["--no-render"] if "--renderer" not in bad else []),
            env_extra={"VK_ICD_FILENAMES": "/nonexistent.json"})
    assert r.returncode == 2, r.stderr
    no_traceback(r)
    after = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    assert after == before
    assert summary(out)["status"] == "completed"


def test_overwrite_replaces_the_run_once_the_new_one_writes(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    r = cli(str(tiny(tmp_path)), "--out", str(out), "--overwrite", "--quiet", "--no-render", "--end-time", "0.02")
    assert r.returncode == 0, r.stderr
    assert summary(out)["simulated_time"] == pytest.approx(0.02)
    assert not [p for p in os.listdir(out) if p.startswith(".replaced")]


# ---- 2. render keeps the frames until the new ones exist ---------------------------------
def test_render_keeps_old_frames_when_the_renderer_fails(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    (out / "frames").mkdir()
    (out / "frames" / "frame_00000.png").write_bytes(b"old frame")
    r = cli("render", str(out), "--renderer", "ggui", env_extra={"VK_ICD_FILENAMES": "/nonexistent.json"})
    assert r.returncode == 2 and "ggui" in r.stderr, r.stderr
    no_traceback(r)
    assert (out / "frames" / "frame_00000.png").read_bytes() == b"old frame"


def test_render_replaces_frames_when_it_succeeds(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    (out / "frames").mkdir()
    (out / "frames" / "stale.png").write_bytes(b"x")
    r = cli("render", str(out), "--renderer", "raster", "--video", "none")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(out / "frames")) == [f"frame_{k:05d}.png" for k in range(5)]


# ---- 3. resume only what matches --------------------------------------------------------
@pytest.mark.parametrize("change, key", [
    (["--set", "physics.gravity=[0.0,-98.1]"], "physics.gravity"),
    (["--precision", "f32"], "precision"),
], ids=["gravity", "precision"])
def test_resume_refuses_a_checkpoint_of_other_settings(tmp_path, finished_run, change, key):
    out = copy_run(finished_run, tmp_path / "o")
    r = cli(str(tiny(tmp_path)), "--resume", str(out), "--end-time", "0.06", "--no-render", "--quiet", *change)
    assert r.returncode == 2, r.stderr
    no_traceback(r)
    assert key in r.stderr and "--resume-anyway" in r.stderr
    assert summary(out)["simulated_time"] == pytest.approx(0.04)  # untouched


def test_resume_refuses_an_edited_scene_file(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    edited = tiny(tmp_path)
    edited.write_text(edited.read_text().replace("dt = 2e-3", "dt = 1e-3"))
    r = cli(str(edited), "--resume", str(out), "--end-time", "0.06", "--no-render", "--quiet")
    assert r.returncode == 2 and "numerics.dt" in r.stderr, r.stderr


def test_a_setting_added_since_the_checkpoint_counts_only_off_its_default():
    """A checkpoint of an older version lacks the keys added since: at their declared default
    (what the old code did) they are no change; at another value, or a key the new version
    lacks, they are."""
    from taichi_mps.app.runner import fingerprint_changes

    old = {"particles.l0": 0.01, "numerics.dt": 1e-3, "wall[0].lo": [0.0, 0.0]}
    new = dict(old, **{"particles.jitter": 0.0, "particles.seed": 0, "wall[0].wall_layers": 2})
    assert fingerprint_changes(old, new) == []
    assert fingerprint_changes(old, dict(new, **{"particles.jitter": 1e-4})) == ["particles.jitter: '(absent)' -> 0.0001"]
    assert fingerprint_changes(old, dict(new, **{"wall[0].wall_layers": 3})) == ["wall[0].wall_layers: '(absent)' -> 3"]
    assert fingerprint_changes(dict(old, gone=1), new) == ["gone: 1 -> '(absent)'"]
    assert fingerprint_changes(old, dict(new, **{"particle count": 5})) == ["particle count: '(absent)' -> 5"]
    assert fingerprint_changes(new, old) != []           # a key the new version lacks is a change


def test_resume_anyway_continues_and_records_the_changes(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    r = cli(str(tiny(tmp_path)), "--resume", str(out), "--end-time", "0.06", "--no-render", "--quiet",
            "--resume-anyway", "--set", "physics.nu=2e-6")
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["simulated_time"] == pytest.approx(0.06)
    assert any(c.startswith("physics.nu") for c in s["resumed_with_changes"])


@pytest.mark.parametrize("damage", ["truncated", "empty", "random", "text", "missing_keys", "format"])
def test_corrupt_newest_checkpoint_falls_back_to_a_good_one(tmp_path, finished_run, damage):
    out = copy_run(finished_run, tmp_path / "o")
    files = checkpoint.all_in(out / "checkpoints")
    assert len(files) >= 2
    newest = files[0]
    raw = open(newest, "rb").read()
    bad = {"truncated": raw[: len(raw) // 2], "empty": b"", "random": os.urandom(2000),
           "text": b"not a checkpoint\n"}.get(damage)
    if damage == "missing_keys":
        d = dict(np.load(newest))
        d.pop("v")
        np.savez(open(newest, "wb"), **d)
    elif damage == "format":
        d = dict(np.load(newest))
        d["format"] = np.int64(99)
        np.savez(open(newest, "wb"), **d)
    else:
        open(newest, "wb").write(bad)
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load(newest)
    # the file itself: one message, exit 2
    r = cli(str(tiny(tmp_path)), "--resume", newest, "--out", str(tmp_path / "x"), "--no-render", "--quiet")
    assert r.returncode == 2, r.stderr
    no_traceback(r)
    # the folder: the next good checkpoint, with a warning
    r = cli(str(tiny(tmp_path)), "--resume", str(out), "--end-time", "0.06", "--no-render")
    assert r.returncode == 0, r.stderr
    assert "skipping" in r.stderr
    assert summary(out)["resumed_from"] == files[1]


# ---- 4. every snapshot survives a resume, 11. CSV columns keep their types ----------------
def test_resume_keeps_every_snapshot_and_integer_columns(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    from taichi_mps.io.vtk import read_pvd

    before = read_pvd(str(out / "particles" / "particles.pvd"))
    r = cli(str(tiny(tmp_path)), "--resume", str(out), "--end-time", "0.06", "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    after = read_pvd(str(out / "particles" / "particles.pvd"))
    assert [t for t, _ in after[: len(before)]] == [t for t, _ in before]
    assert len(after) == 7  # t = 0, 0.01, ..., 0.06
    lines = (out / "probes.csv").read_text().splitlines()
    head = lines[0].split(",")
    for line in lines[1:]:
        row = dict(zip(head, line.split(",")))
        for c in ("step", "cg_iterations", "n_fluid", "n_removed"):
            assert row[c].isdigit(), (c, row[c])


# ---- 5. no traceback anywhere -----------------------------------------------------------
def test_out_that_is_a_file_or_under_a_file(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (f, f / "sub"):
        r = cli(str(tiny(tmp_path)), "--out", str(out), "--no-render", "--quiet")
        assert r.returncode == 2 and str(out) in r.stderr, r.stderr
        no_traceback(r)
    assert f.read_text() == "x"


@pytest.mark.parametrize("sets, message", [
    (["particles.l0=1e-30"], "particles"),
    (["domain.hi=[1e5,1e5]"], "neighbour-grid cells"),
])
def test_absurd_sizes_are_refused(tmp_path, sets, message):
    args = [a for s in sets for a in ("--set", s)]
    r = cli(str(tiny(tmp_path)), "--out", str(tmp_path / "o"), "--no-render", "--quiet", *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    no_traceback(r)


@pytest.mark.parametrize("args, message", [
    (["--case", "mpsbasic_2d:abc"], "abc"),
    (["--steps", "-1"], "--steps"),
    (["--case", "mpsbasic_2d:0.05", "--steps", "1", "--warmup", "0", "--json", "{file}/x.json"], "cannot"),
])
def test_bench_bad_arguments(tmp_path, args, message):
    f = tmp_path / "file"
    f.write_text("")
    r = cli("bench", *[a.replace("{file}", str(f)) for a in args])
    assert r.returncode == 2 and message in r.stderr, r.stderr
    no_traceback(r)


def test_render_truncated_snapshot_and_plot_malformed_csv(tmp_path, finished_run):
    out = copy_run(finished_run, tmp_path / "o")
    vtp = sorted((out / "particles").glob("*.vtp"))[1]
    vtp.write_bytes(vtp.read_bytes()[:300])
    r = cli("render", str(out), "--renderer", "raster", "--video", "none")
    assert r.returncode == 2 and vtp.name in r.stderr, r.stderr
    no_traceback(r)
    with open(out / "probes.csv", "a") as fh:
        fh.write("0.5,1,oops\n")
    r = cli("plot", str(out))
    assert r.returncode == 2 and "probes.csv" in r.stderr, r.stderr
    no_traceback(r)


def _start(tmp_path, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "taichi_mps", str(tiny(tmp_path)), "--no-render", *args],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_during_start_up_exits_130_cleanly(tmp_path, inherited):
    """Ctrl-C once the package runs (Taichi's banner, printed on its import, is the marker:
    the scene, ti.init and the particles come after it), also when the process was started
    with SIGINT ignored, as a shell starts background jobs (the signal was lost then and the
    run went on to completion).  Before the package's first line nothing of ours can see it."""
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if inherited == "ignored" else None
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "taichi_mps", str(tiny(tmp_path)), "--no-render", "--out",
                             str(tmp_path / "o")], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=env, preexec_fn=pre)
    first = proc.stdout.readline()
    assert first.startswith("[Taichi]"), first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])
def test_stop_signals_flush_checkpoint_and_exit(tmp_path, sig, code):
    """7. SIGTERM and SIGHUP (batch schedulers) stop like Ctrl-C; a second signal during
    the flush does not cut it short."""
    out = tmp_path / "o"
    proc = _start(tmp_path, "--out", str(out), "--end-time", "100")
    deadline = time.time() + 240
    while time.time() < deadline and not (out / "probes.csv").exists():
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(sig)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err[-2000:]
    assert "Traceback" not in err
    s = summary(out)
    assert s["status"] == "interrupted" and s["signal"] == signal.Signals(sig).name
    assert checkpoint.load(s["last_checkpoint"])["steps"] == s["steps"] > 0


def test_disk_full_mid_run_is_a_failed_run_not_a_traceback(tmp_path, f64, monkeypatch):
    """ENOSPC while writing: status failed (exit 3) with the reason; what was written stays."""
    import errno

    from taichi_mps.app.runner import Runner
    from taichi_mps.io import atomic
    from taichi_mps.scene.schema import load_scene

    scene = load_scene(str(tiny(tmp_path)))
    r = Runner(scene, str(tmp_path / "o"), quiet=True)
    real = atomic.write_bytes
    calls = {"n": 0}

    def full(path, data):
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(atomic, "write_bytes", full)
    s = r.execute()
    assert s["status"] == "failed" and "No space left" in s["reason"] and s["exit_status"] == 3
    assert probes_csv.read(str(tmp_path / "o" / "probes.csv"))["t"][0] == 0.0


def test_unexpected_error_prints_a_message_and_keeps_the_traceback(tmp_path, f64, monkeypatch, capsys):
    from taichi_mps.app import cli as cli_mod
    from taichi_mps.solver import simulation

    def boom(self, dt=None, timer=None):
        raise ZeroDivisionError("synthetic")

    monkeypatch.setattr(simulation.Simulation, "step", boom)
    code = cli_mod.main([str(tiny(tmp_path)), "--out", str(tmp_path / "o"), "--no-render", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "synthetic" in err and "Traceback" not in err
    path = err.split("traceback is in ")[1].split(";")[0]
    assert "ZeroDivisionError" in open(path).read()


# ---- 6. the memory guard counts the neighbour grid ----------------------------------------
def test_memory_guard_counts_the_grid(tmp_path, f64, monkeypatch):
    from taichi_mps.app import runner
    from taichi_mps.errors import RunError
    from taichi_mps.scene.build import count_particles, solver_params
    from taichi_mps.scene.schema import load_scene

    scene = load_scene(str(tiny(tmp_path)), ["domain.hi=[1500.0,1500.0]"])
    monkeypatch.setattr(runner.backend, "available_memory", lambda: 2**30 // 2)
    with pytest.raises(RunError, match="neighbour grid of"):
        runner.check_memory(scene, count_particles(scene), solver_params(scene))
    small = load_scene(str(tiny(tmp_path)))
    runner.check_memory(small, count_particles(small), solver_params(small))


# ---- 8. outputs honour the umask ---------------------------------------------------------
@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_outputs_honour_the_umask(tmp_path, mask, mode):
    from taichi_mps.io.atomic import write_json

    old = os.umask(mask)
    try:
        write_json(tmp_path / "s.json", {"a": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "s.json").st_mode) == mode


def test_run_outputs_are_0644(finished_run):
    for name in ("probes.csv", "summary.json"):
        assert stat.S_IMODE(os.stat(finished_run / name).st_mode) == 0o644
    for f in list((finished_run / "particles").iterdir()) + list((finished_run / "checkpoints").iterdir()):
        assert stat.S_IMODE(os.stat(f).st_mode) == 0o644, f


# ---- 9. geometry checks ------------------------------------------------------------------
@pytest.mark.parametrize("extra, message", [
    ('\n[[wall]]\ntype = "box"\nlo = [0.3, 0.0]\nhi = [0.4, 0.1]\n', "wall[0] and wall[1] overlap"),
    ('\n[[probe]]\nname = "q"\nkind = "pressure"\nposition = [3.0, 0.1]\n', "probe[1] (q).position"),
    ('\n[[probe]]\nname = "q"\nkind = "pressure"\nmethod = "kernel"\nposition = [-0.12, 0.1]\n', "inside a wall"),
    ('\n[[probe]]\nname = "q"\nkind = "water_level"\nx = [9.0]\n', "probe[1] (q).x"),
], ids=["walls", "outside", "in_wall", "gauge"])
def test_geometry_faults_exit_2_naming_the_entries(tmp_path, extra, message):
    r = cli(str(tiny(tmp_path, extra)), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 2 and message in r.stderr, r.stderr
    no_traceback(r)


# ---- 11. small ones ----------------------------------------------------------------------
def test_scene_directory_is_reported_as_such(tmp_path):
    r = cli(str(tmp_path), "--no-render")
    assert r.returncode == 2 and "is a directory" in r.stderr, r.stderr


def test_quiet_prints_nothing(tmp_path):
    r = cli(str(tiny(tmp_path)), "--out", str(tmp_path / "o"), "--no-render", "--quiet", "--end-time", "0.01")
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", (r.stdout, r.stderr)
