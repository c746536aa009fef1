"""Reliability, round three: one test per defect (names that write outside their run, CSV
columns broken by a name, summary.json that strict JSON parsers reject)."""
import json
import math
import re

import pytest

from helpers import TINY, cli, summary
from taichi_mps.io import forces_csv, probes_csv
from taichi_mps.scene.schema import SceneError, scene_from_dict, load_scene

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib


def _scene_text(name=None, probe=None, solid=None):
    text = TINY
    if name is not None:
        text = text.replace('name = "tiny"', f"name = {json.dumps(name)}")
    if solid is not None:
        text = text.replace('type = "tank"', f'type = "tank"\nname = {json.dumps(solid)}')
    if probe is not None:
        text += f'\n[[probe]]\nname = {json.dumps(probe)}\nkind = "fluid_count"\n'
    return text


UNSAFE = ["../../../../x", "/tmp/abs", "sub/dir", "..", ".hidden", "a,b", 'q"uote', "new\nline", "", " lead",
          "trail ", "a\\b"]


# an empty scene or solid name is the default (the file's name; an unnamed solid): probes only
@pytest.mark.parametrize("where, bad", [(w, b) for w in ("name", "probe", "solid") for b in UNSAFE
                                        if b or w == "probe"], ids=repr)
def test_names_that_become_files_are_safe_file_names(tmp_path, where, bad):
    """Item 1/2: a scene, probe or solid name that could leave its folder (/, .., absolute) or
    break a CSV row (comma, quote, newline) is refused naming the key; a safe one loads."""
    raw = tomllib.loads(_scene_text(**{where: bad}))
    key = {"name": "name", "probe": r"probe\[0\].name", "solid": r"wall\[0\].name"}[where]
    with pytest.raises(SceneError, match=rf"x.toml: {key} = .*expected a name of letters, digits") as err:
        scene_from_dict(raw, "x.toml")
    assert "\n" not in str(err.value)      # one line, the value escaped
    ok = scene_from_dict(tomllib.loads(_scene_text(**{where: "H1 gauge-2.5_mm+"})), "x.toml")
    assert ok is not None


def test_a_run_named_outside_its_folder_writes_nothing(tmp_path):
    """Item 1: ``name = "../../x"`` without --out is exit 2 and writes nothing anywhere."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "s.toml").write_text(_scene_text(name="../../escaped"))
    r = cli("s.toml", "--no-render", "--quiet", cwd=str(work))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "name" in r.stderr and "expected a name of letters" in r.stderr
    assert not (tmp_path / "escaped").exists() and not (work / "renders").exists()


def test_a_scene_file_name_is_made_a_safe_run_name(tmp_path):
    """Without ``name`` the run folder comes from the file's name, its unsafe characters made '_'."""
    p = tmp_path / "my tank, v2.toml"
    p.write_text(TINY.replace('name = "tiny"\n', ""))
    assert load_scene(p).name == "my_tank__v2"


def test_csv_files_keep_their_columns_whatever_the_names(tmp_path):
    """Item 2: probes.csv and forces.csv are written and read by the csv module: a column or
    solid name with a comma or quote (from a Python caller, past the scene check) stays one
    cell, and the round trip gives the values back."""
    path = tmp_path / "probes.csv"
    t = probes_csv.ProbeTable(str(path), ['a,b', 'q"'])
    row = {c: 0.0 for c in t.columns}
    row.update({"step": 1, "a,b": 1.5, 'q"': float("nan")})
    t.add(row)
    t.flush()
    back = probes_csv.read(str(path))
    assert list(back) == t.columns and back["a,b"] == [1.5] and math.isnan(back['q"'][0])
    f = forces_csv.ForceTable(str(tmp_path / "forces.csv"), ["Fx", "Fy", "Mz"])
    f.add(0.5, "left, wall", [1.0, 2.0, 3.0])
    f.flush()
    head, rows = forces_csv.read_rows(str(tmp_path / "forces.csv"))
    assert head == ["t", "name", "Fx", "Fy", "Mz"] and rows == [[0.5, "left, wall", 1.0, 2.0, 3.0]]


def test_summary_json_is_strict_json(tmp_path):
    """Item 7: where a still tank can release no energy the budget's scale is not a number;
    summary.json writes it as null, so that a strict parser (no NaN) reads the file."""
    (tmp_path / "s.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.01"))
    r = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr

    def refuse(token):
        raise ValueError(f"non-standard JSON constant {token}")

    text = (tmp_path / "o" / "summary.json").read_text()
    s = json.loads(text, parse_constant=refuse)
    assert s["energy"]["released"] is None
    assert summary(tmp_path / "o")["status"] == "completed"


def test_a_missing_backend_is_refused_and_gpu_falls_back_aloud(tmp_path):
    """Item 4: --arch cuda where there is no CUDA is exit 2 naming what was found, with nothing
    written (Taichi itself would run on the CPU and the summary would say cuda); --arch gpu
    may fall back to the CPU, with a warning on the terminal and in summary.json."""
    (tmp_path / "s.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.01"))
    r = cli(str(tmp_path / "s.toml"), "--arch", "cuda", "--out", str(tmp_path / "c"), "--no-render")
    if r.returncode == 0:   # a machine with CUDA: it ran there
        assert summary(tmp_path / "c")["device_arch"] == "cuda"
    else:
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "--arch cuda: no CUDA device or driver found here (Taichi found x64)" in r.stderr
        assert not (tmp_path / "c").exists()
    r = cli(str(tmp_path / "s.toml"), "--arch", "gpu", "--out", str(tmp_path / "g"), "--no-render")
    assert r.returncode == 0, r.stderr
    s = summary(tmp_path / "g")
    if s["device_arch"] in ("x64", "arm64"):
        assert "--arch gpu found no GPU: running on the CPU" in r.stderr
        assert any("--arch gpu found no GPU" in w for w in s["warnings"]), s["warnings"]


def test_help_lists_the_commands_and_what_each_case_is():
    """Item 17 (first part): --help names every command; validate --help says what each case is."""
    r = cli("--help")
    assert r.returncode == 0
    for cmd in ("validate", "sweep", "render", "plot", "bench"):
        assert f"\n  {cmd} " in r.stdout, cmd
    r = cli("validate", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for case in ("gradient:", "onset:", "hydrostatic:", "lobovsky:", "dambreak:", "spheric2:", "forces:"):
        assert case in text, case
    assert "folder of the reports" in text


def test_list_builds_are_cumulative_across_a_resume(tmp_path):
    """Item 9: neighbour_list_builds counts from the run's start like steps and the CG
    statistics: a run resumed from its checkpoint reports the uninterrupted run's count."""
    text = TINY.replace("end_time = 0.1", "end_time = 0.2\ncheckpoint_interval = 0.1")
    (tmp_path / "s.toml").write_text(text)
    full = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "full"), "--no-render", "--quiet")
    part = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "part"), "--no-render", "--quiet",
               "--end-time", "0.1")
    assert full.returncode == 0 and part.returncode == 0, part.stderr
    res = cli(str(tmp_path / "s.toml"), "--resume", str(tmp_path / "part"), "--no-render", "--quiet")
    assert res.returncode == 0, res.stderr
    a, b = summary(tmp_path / "full"), summary(tmp_path / "part")
    assert b["steps"] == a["steps"] and b["neighbour_list_builds"] == a["neighbour_list_builds"] > 1, \
        (a["neighbour_list_builds"], b["neighbour_list_builds"])


def test_the_last_good_checkpoint_is_from_before_the_failure(tmp_path):
    """Item 5: a block falling out of a wall-less domain stops for lost fluid; the last good
    checkpoint is the newest from before the loss was detected (fluid in it), no checkpoint holds
    the emptied state, and resuming from the run's folder does not "complete" without fluid."""
    text = TINY.replace('[[wall]]\ntype = "tank"\nlo = [0.0, 0.0]\nhi = [0.3, 0.4]\n', "")
    text = text.replace("end_time = 0.1", "end_time = 1.0\ncheckpoint_interval = 0.05")
    text = text.replace("lo = [-0.5, -0.5]", "lo = [-0.5, -0.2]")
    (tmp_path / "s.toml").write_text(text)
    r = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 3, r.stderr
    s = summary(tmp_path / "o")
    assert s["status"] == "diverged" and "particles lost" in s["reason"]
    import numpy as np

    for p in sorted((tmp_path / "o" / "checkpoints").glob("*.npz")):
        with np.load(p) as z:
            assert (z["kind"] == 0).sum() == 36, p          # every checkpoint holds the whole block
    assert s["last_checkpoint"] and s["last_checkpoint"].endswith(sorted(
        (tmp_path / "o" / "checkpoints").glob("*.npz"))[-1].name)
    again = cli(str(tmp_path / "s.toml"), "--resume", str(tmp_path / "o"), "--no-render", "--quiet")
    assert again.returncode == 3 and summary(tmp_path / "o")["status"] == "diverged", again.stderr


def test_a_checkpoint_that_cannot_be_a_state_is_refused(tmp_path):
    """Item 6: hand-edited kinds, a negative step count, a NaN position or time, or no fluid
    left: the checkpoint is refused like a corrupt one -- the folder's newest valid one is taken
    instead with a warning naming the refused one (each damage), --resume FILE is exit 2 naming
    the file and --resume DIR resumes from the older one (the CLI, for one damage)."""
    import shutil

    import numpy as np

    from taichi_mps.app.rundir import find_resume
    from taichi_mps.io import checkpoint

    text = TINY.replace("end_time = 0.1", "end_time = 0.04\ncheckpoint_interval = 0.02")
    (tmp_path / "s.toml").write_text(text)
    r = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    for damage in ["kinds_all_7", "negative_steps", "nan_position", "no_fluid", "nan_time"]:
        run = tmp_path / damage
        shutil.copytree(tmp_path / "o", run)
        files = checkpoint.all_in(str(run / "checkpoints"))
        assert len(files) >= 2
        newest = files[0]
        with np.load(newest) as z:
            d = {k: z[k].copy() for k in z.files}
        if damage == "kinds_all_7":
            d["kind"][:] = 7
        elif damage == "negative_steps":
            d["steps"] = np.int64(-5)
        elif damage == "nan_position":
            d["x"][0, 0] = np.nan
        elif damage == "nan_time":
            d["time"] = np.float64(np.nan)
        else:
            d["kind"][d["kind"] == 0] = 3
        np.savez_compressed(newest, **d)
        with pytest.raises(checkpoint.CheckpointError):
            checkpoint.load(newest)
        warned = []
        path, data = find_resume(str(run), warned.append)
        assert path == files[1] and len(warned) == 1 and newest in warned[0], (damage, warned)
    one = cli(str(tmp_path / "s.toml"), "--resume", newest, "--no-render", "--quiet", "--out", str(run))
    assert one.returncode == 2 and "Traceback" not in one.stderr and newest in one.stderr, one.stderr
    res = cli(str(tmp_path / "s.toml"), "--resume", str(run), "--no-render", "--end-time", "0.06")
    assert res.returncode == 0 and "skipping" in res.stderr, res.stderr
    s = summary(run)
    assert s["resumed_from"] == files[1] and s["particles"]["fluid"] == 36


def test_zero_gravity_says_which_checks_are_off(tmp_path):
    """Item 7: without gravity the energy and speed checks have no scale; the run says so."""
    (tmp_path / "s.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.01")
                                     + "\n[physics]\ngravity = [0.0, 0.0]\n")
    r = cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    w = summary(tmp_path / "o")["warnings"]
    assert any("gravity is zero" in x and "energy" in x and "speed" in x for x in w), w
    assert "gravity is zero" in r.stderr


def test_bad_input_found_late_is_still_exit_2(tmp_path):
    """Item 15 (two of its cases): a nearest_wall pressure probe in a scene without walls, and
    `plot` on a corrupt summary.json, were internal failures (exit 1); both are bad input."""
    text = TINY.replace('[[wall]]\ntype = "tank"\nlo = [0.0, 0.0]\nhi = [0.3, 0.4]\n', "")
    text += '\n[[probe]]\nname = "w"\nkind = "pressure"\nposition = [0.1, 0.0]\nmethod = "nearest_wall"\n'
    (tmp_path / "nw.toml").write_text(text)
    r = cli(str(tmp_path / "nw.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert 'probe[0] (w).method = "nearest_wall": the scene has no [[wall]]' in r.stderr
    assert not (tmp_path / "o").exists()
    (tmp_path / "ok.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.01"))
    assert cli(str(tmp_path / "ok.toml"), "--out", str(tmp_path / "p"), "--no-render", "--quiet").returncode == 0
    (tmp_path / "p" / "summary.json").write_text("{bad")
    r = cli("plot", str(tmp_path / "p"))
    assert r.returncode == 2 and "not a run summary" in r.stderr and "internal failure" not in r.stderr, r.stderr


def test_sweep_resume_reuses_only_runs_of_the_same_settings(tmp_path):
    """Item 3: --resume keeps a finished run (and its exit code) only when its resolved
    configuration is this sweep's; after another --set or --end-time it is run again."""
    import csv as csvmod

    (tmp_path / "s.toml").write_text(TINY)
    out = tmp_path / "sw"
    args = ["sweep", str(tmp_path / "s.toml"), "--vary", "numerics.dt=2e-3,1e-3", "--jobs", "2",
            "--end-time", "0.01", "--out", str(out)]
    assert cli(*args).returncode == 0
    run = out / "dt=2e-3"
    stamp = (run / "summary.json").stat().st_mtime_ns

    def rows():
        with open(out / "sweep.csv") as fh:
            return list(csvmod.DictReader(fh))

    r = cli(*args, "--resume")
    assert r.returncode == 0, r.stderr
    assert (run / "summary.json").stat().st_mtime_ns == stamp                 # same settings: kept
    assert [row["exit_code"] for row in rows()] == ["0", "0"]                  # its exit code too
    r = cli(*args, "--resume", "--set", "physics.nu=1e-2")
    assert r.returncode == 0, r.stderr
    assert summary(run)["config"]["physics"]["nu"] == 1e-2                      # run again
    r = cli(*args[:-4], "--end-time", "0.02", "--out", str(out), "--resume", "--set", "physics.nu=1e-2")
    assert r.returncode == 0, r.stderr
    assert summary(run)["simulated_time"] == pytest.approx(0.02)


def test_a_sweep_checks_geometry_up_front_and_keeps_every_failure_s_reason(tmp_path):
    """Item 13: a combination whose geometry is bad fails the whole sweep before anything runs
    (exit 2, naming it); a run that still fails on bad input keeps its message in sweep.csv."""
    from taichi_mps.app import sweep

    (tmp_path / "s.toml").write_text(TINY)
    r = cli("sweep", str(tmp_path / "s.toml"), "--vary", "fluid.0.lo=[0.0,0.0],[-0.1,0.0]", "--end-time", "0.01",
            "--out", str(tmp_path / "sw"))
    assert r.returncode == 2 and "sweep combination fluid.0.lo=[-0.1,0.0]" in r.stderr and "overlaps" in r.stderr, \
        r.stderr
    assert not (tmp_path / "sw").exists()
    failed = {"out": str(tmp_path / "sw" / "x"), "record": None, "exit_code": 2,
              "stderr": "[Taichi] version\nerror: s.toml: wall[1].file: cannot read: No such file or directory\n"}
    row = sweep.row_of(failed, [("numerics.dt", "1e-3")], load_scene(tmp_path / "s.toml"))
    assert row["status"] == "failed" and row["reason"] == "s.toml: wall[1].file: cannot read: No such file or directory"


def test_messages_say_what_is_wrong(tmp_path):
    """Item 16 (six of its cases): a UTF-8 byte-order mark is read, not a syntax error; a
    boolean is shown as TOML writes it; a FIFO or a broken link is "not a regular file", not
    "no such file"; --out "" and --threads-per-run 0 are refused; a --no-render run that
    diverges does not speak of frames and video."""
    import os

    (tmp_path / "bom.toml").write_bytes("\ufeff".encode() + TINY.replace("end_time = 0.1", "end_time = 0.01").encode())
    assert load_scene(tmp_path / "bom.toml").name == "tiny"
    with pytest.raises(SceneError, match=r"particles.dim = true: expected one of 2, 3"):
        scene_from_dict(tomllib.loads(TINY.replace("dim = 2", "dim = true")), "x.toml")
    os.mkfifo(tmp_path / "fifo.toml")
    os.symlink(tmp_path / "gone.toml", tmp_path / "link.toml")
    for name in ("fifo.toml", "link.toml"):
        r = cli(str(tmp_path / name), "--no-render")
        assert r.returncode == 2 and "is not a regular file" in r.stderr, r.stderr
    r = cli(str(tmp_path / "bom.toml"), "--out", "", "--no-render")
    assert r.returncode == 2 and '--out ""' in r.stderr and not (tmp_path / "renders").exists(), r.stderr
    r = cli("sweep", str(tmp_path / "bom.toml"), "--vary", "numerics.dt=1e-3,2e-3", "--threads-per-run", "0",
            "--out", str(tmp_path / "sw"))
    assert r.returncode == 2 and "--threads-per-run 0: expected at least 1" in r.stderr, r.stderr
    (tmp_path / "div.toml").write_text(TINY.replace("dt = 2e-3", "dt = 0.5\ncourant = 0"))
    r = cli(str(tmp_path / "div.toml"), "--out", str(tmp_path / "d"), "--no-render", "--quiet")
    assert r.returncode == 3 and "The run diverged" in r.stderr, r.stderr
    assert "frames and video" not in r.stderr


def _signal_when(proc, ready, sig, what, timeout=120.0):
    """Send ``sig`` to ``proc`` once ``ready()`` holds (fail with ``what`` if it never does
    within ``timeout`` s; the signal goes anyway); its stderr."""
    import time

    try:
        deadline = time.time() + timeout
        while not ready():
            if time.time() > deadline:
                pytest.fail(what)
            time.sleep(0.05)
    finally:
        proc.send_signal(sig)
        err = proc.communicate(timeout=timeout)[1]
    return err


def test_overwrite_then_sigkill_keeps_the_old_run(tmp_path):
    """Item 11: --overwrite keeps the old run (moved aside in the folder) until the new run has
    ended with its summary; a new run killed outright after its first outputs leaves it whole."""
    import os
    import signal
    import subprocess
    import sys

    from helpers import ROOT

    (tmp_path / "s.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.02"))
    out = tmp_path / "o"
    assert cli(str(tmp_path / "s.toml"), "--out", str(out), "--no-render", "--quiet").returncode == 0
    old = (out / "probes.csv").read_text()
    (tmp_path / "long.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 50.0"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "taichi_mps", str(tmp_path / "long.toml"), "--out", str(out),
                             "--overwrite", "--no-render", "--quiet"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    def new_rows():    # the new run's first rows are on disk
        p = out / "probes.csv"
        return p.exists() and p.read_text() != old and len(p.read_text().splitlines()) > 3

    _signal_when(proc, new_rows, signal.SIGKILL, "the new run wrote no rows")
    aside = [d for d in out.iterdir() if d.name.startswith(".replaced-")]
    assert len(aside) == 1 and (aside[0] / "probes.csv").read_text() == old
    assert summary(out)["status"] == "running"      # item 16: the killed run's own summary
    assert (aside[0] / "summary.json").is_file()
    # a run that ends normally removes the one it replaced
    assert cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "p"), "--no-render", "--quiet").returncode == 0
    assert cli(str(tmp_path / "s.toml"), "--out", str(tmp_path / "p"), "--no-render", "--quiet",
               "--overwrite").returncode == 0
    assert not [d for d in (tmp_path / "p").iterdir() if d.name.startswith(".replaced-")]


def test_a_polygon_that_crosses_itself_is_refused(tmp_path):
    """Item 8 (2D): a bowtie polygon is exit 2 naming its two crossing edges; the same points in
    outline order, and a concave polygon, load."""
    base = tomllib.loads(TINY.replace("end_time = 0.1", "end_time = 0.01"))

    def with_wall(vertices):
        raw = dict(base)
        raw["wall"] = base["wall"] + [{"type": "mesh", "vertices": vertices}]
        return raw

    bowtie = [[0.1, 0.0], [0.2, 0.1], [0.2, 0.0], [0.1, 0.1]]
    with pytest.raises(SceneError, match=r"wall\[1\]: the polygon crosses itself \(edge 0: .* and edge 2"):
        from taichi_mps.scene.build import build
        build(scene_from_dict(with_wall(bowtie), "x.toml"))
    from taichi_mps.scene.mesh import _self_crossing
    import numpy as np

    def seg(pts):
        pts = np.asarray(pts, float)
        return np.stack([pts, np.roll(pts, -1, axis=0)], 1)

    assert _self_crossing(seg([[0.1, 0.0], [0.2, 0.0], [0.2, 0.1], [0.1, 0.1]])) is None
    assert _self_crossing(seg([[0, 0], [4, 0], [4, 4], [2, 1], [0, 4]])) is None        # concave
    assert _self_crossing(seg(bowtie)) == (0, 2)


def _rendered_run(tmp_path):
    """A tiny run with 50 snapshots, its frames and its video (the raster renderer)."""
    text = TINY.replace("frame_interval = 0.0", "frame_interval = 0.002\nwidth = 320\nheight = 240") \
        .replace("output_interval = 0.01", "output_interval = 0.01\nsnapshot_interval = 0.002")
    (tmp_path / "r.toml").write_text(text)
    out = tmp_path / "r"
    r = cli(str(tmp_path / "r.toml"), "--out", str(out), "--renderer", "raster", "--quiet")
    assert r.returncode == 0, r.stderr
    return out


def _frames_and_video(out):
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and (p.parent.name == "frames" or p.name.startswith("video"))}


def test_render_swaps_frames_and_video_in_together(tmp_path):
    """Item 10: `render` with a failing encoder, and `render` stopped by SIGINT halfway through its
    frames, keep the old frames and video byte for byte and leave no staging files; a render that
    completes replaces both.  Also item 16: --camera on a 2D run is refused."""
    import os
    import signal
    import subprocess
    import sys

    from helpers import ROOT

    out = _rendered_run(tmp_path)
    before = _frames_and_video(out)
    assert "video.mp4" in before and sum(k.startswith("frames/") for k in before) > 40
    broken = tmp_path / "ffmpeg"
    broken.write_text("#!/bin/sh\necho 'encoder exploded' >&2\nexit 1\n")
    broken.chmod(0o755)
    r = cli("render", str(out), "--renderer", "raster", "--color-by", "speed",
            env_extra={"IMAGEIO_FFMPEG_EXE": str(broken)})
    assert r.returncode == 2 and "the video encoder failed" in r.stderr, r.stderr
    assert _frames_and_video(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in out.iterdir()
                                                           if ".new-" not in p.name and ".part" not in p.name)

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "taichi_mps", "render", str(out), "--renderer", "raster",
                             "--color-by", "speed"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    def new_frames():  # some of the new frames are written
        staged = [d for d in out.iterdir() if d.name.startswith("frames.new-")]
        return bool(staged) and len(list(staged[0].glob("frame_*.png"))) >= 5

    err = _signal_when(proc, new_frames, signal.SIGINT, "render wrote no new frames")
    assert proc.returncode == 130, err
    assert _frames_and_video(out) == before
    assert not [p for p in out.iterdir() if ".new-" in p.name or ".part" in p.name]

    r = cli("render", str(out), "--renderer", "raster", "--color-by", "speed")
    assert r.returncode == 0, r.stderr
    after = _frames_and_video(out)
    assert after.keys() == before.keys() and after["video.mp4"] != before["video.mp4"]
    assert not [p for p in out.iterdir() if ".new-" in p.name or ".old-" in p.name or ".part" in p.name]
    r = cli("render", str(out), "--camera", "1,1,1,0,0,0")
    assert r.returncode == 2 and "--camera" in r.stderr and "2D run" in r.stderr, r.stderr


def test_a_run_whose_encoder_fails_keeps_its_frames_and_says_so(tmp_path):
    """Item 10 (the run): a failing encoder at the end of a run is a warning naming the frames
    and the `render` command that encodes them again, not an internal failure."""
    broken = tmp_path / "ffmpeg"
    broken.write_text("#!/bin/sh\nexit 1\n")
    broken.chmod(0o755)
    text = TINY.replace("frame_interval = 0.0", "frame_interval = 0.02\nwidth = 320\nheight = 240")
    (tmp_path / "e.toml").write_text(text)
    out = tmp_path / "e"
    r = cli(str(tmp_path / "e.toml"), "--out", str(out), "--renderer", "raster", "--quiet",
            env_extra={"IMAGEIO_FFMPEG_EXE": str(broken)})
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["status"] == "completed_with_warnings"
    assert any("the video encoder failed" in w and "render" in w for w in s["warnings"]), s["warnings"]
    assert len(list((out / "frames").glob("frame_*.png"))) == s["frames"] > 0
    assert not (out / "video.mp4").exists() and not list(out.glob("*.part*"))


def test_a_full_disk_is_exit_3_and_resume_writes_what_failed(tmp_path, monkeypatch, f64, capsys):
    """Item 12: a write that fails for a full disk (ENOSPC, injected into the snapshot writer at
    the 12th snapshot) stops the run as ``failed``, exit 3, with summary.json's reason in the
    terminal; the final checkpoint records the snapshot that was due, and the resume writes it:
    the snapshot series and probes.csv rows are the uninterrupted run's."""
    import errno

    from taichi_mps.app import cli, outputs
    from taichi_mps.io.probes_csv import read
    from taichi_mps.io.vtk import read_pvd

    text = TINY.replace("end_time = 0.1", "end_time = 0.06").replace(
        "output_interval = 0.01", "output_interval = 0.01\nsnapshot_interval = 0.002")
    (tmp_path / "s.toml").write_text(text)
    args = [str(tmp_path / "s.toml"), "--no-render", "--quiet", "--precision", "f64", "--arch", "cpu"]
    real, calls = outputs.write_vtp, []

    def full_disk(path, *a, **k):
        calls.append(path)
        if len(calls) == 12:
            raise OSError(errno.ENOSPC, "No space left on device", path)
        return real(path, *a, **k)

    def no_space(run_dir):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs, "write_vtp", full_disk)
    from taichi_mps.render import plots
    monkeypatch.setattr(plots, "plot_run", no_space)   # the disk is still full for the plots
    capsys.readouterr()
    assert cli.main(args + ["--out", str(tmp_path / "run")]) == 3
    err = capsys.readouterr().err
    s = summary(tmp_path / "run")
    assert s["status"] == "failed" and "No space left on device" in s["reason"] and s["exit_status"] == 3
    assert f"The run failed: {s['reason']}." in err
    assert s["last_checkpoint"] and "Traceback" not in err and "plots could not be written" in err
    pvd = tmp_path / "run" / "particles" / "particles.pvd"
    assert len(read_pvd(str(pvd))) == 11                    # the 12th snapshot is missing
    monkeypatch.setattr(outputs, "write_vtp", real)
    assert cli.main(args + ["--out", str(tmp_path / "run"), "--resume", str(tmp_path / "run")]) == 0
    # the uninterrupted run's series: a snapshot every 0.002 s, a row every 0.01 s
    assert [round(t, 9) for t, _ in read_pvd(str(pvd))] == [round(0.002 * k, 9) for k in range(31)]
    assert [round(t, 9) for t in read(str(tmp_path / "run" / "probes.csv"))["t"]] == \
        [round(0.01 * k, 9) for k in range(7)]


class _FakeServer:
    """A TCP server that accepts and then stays silent, or answers anything with HTTP."""

    def __init__(self, mode):
        import socket
        import threading

        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen()
        self.address = f"tcp://127.0.0.1:{self.srv.getsockname()[1]}"
        self.conns = []

        def serve():
            while True:
                try:
                    c, _ = self.srv.accept()
                except OSError:
                    return
                self.conns.append(c)
                if mode == "http":
                    try:
                        c.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello" * 50)
                    except OSError:
                        pass

        threading.Thread(target=serve, daemon=True).start()

    def close(self):
        for c in self.conns:
            c.close()
        self.srv.close()


def test_a_bad_scheduler_is_exit_2_within_a_timeout_and_writes_nothing(tmp_path):
    """Item 14: --scheduler notaurl, a server that is not Dask's, and one that accepts and never
    answers are exit 2 (or UsageError) with a message naming the address, in bounded time, and
    leave no sweep folder (item 16)."""
    import time

    pytest.importorskip("dask.distributed")
    from taichi_mps.app.sweep import connect
    from taichi_mps.errors import UsageError

    (tmp_path / "s.toml").write_text(TINY)
    vary = ["sweep", str(tmp_path / "s.toml"), "--vary", "numerics.dt=1e-3,2e-3"]
    r = cli(*vary, "--scheduler", "notaurl", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and "expected tcp://HOST:PORT" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "a").exists()
    http = _FakeServer("http")
    try:
        r = cli(*vary, "--scheduler", http.address, "--out", str(tmp_path / "b"), timeout=120)
    finally:
        http.close()
    assert r.returncode == 2 and f"--scheduler {http.address}: cannot connect to a Dask scheduler" in r.stderr, \
        r.stderr
    assert not (tmp_path / "b").exists()
    silent = _FakeServer("silent")
    t0 = time.time()
    try:
        with pytest.raises(UsageError, match="cannot connect to a Dask scheduler .no answer within 6 s"):
            connect(silent.address, timeout=1.0)
    finally:
        silent.close()
    assert time.time() - t0 < 30


@pytest.mark.parametrize("dim", [2, 3])
def test_a_self_overlapping_mesh_is_the_union_of_its_bodies(tmp_path, f64, dim):
    """Item 8 (3D; 2D by its section): one watertight STL of two overlapping boxes carves the
    fluid of their union -- none left in the overlap, where parity saw 'outside': the fluid
    is the tank's less the sites inside either box; a file turned inside out gives the same."""
    trimesh = pytest.importorskip("trimesh")
    import numpy as np

    from taichi_mps.scene.build import build_particles_owned
    from taichi_mps.state import FLUID

    l0 = 0.01
    boxes = [([0.05, 0.0, 0.0], [0.15, 0.1, 0.12]), ([0.1, 0.0, 0.05], [0.22, 0.1, 0.16])]
    parts = []
    for lo, hi in boxes:
        m = trimesh.creation.box(extents=np.subtract(hi, lo) + [0, 0.4 if dim == 2 else 0, 0])
        m.apply_translation(np.add(lo, hi) / 2)
        parts.append(m)
    both = trimesh.util.concatenate(parts)
    both.export(tmp_path / "two.stl")
    inverted = both.copy()
    inverted.invert()
    inverted.export(tmp_path / "inv.stl")

    keep = [0, 2] if dim == 2 else [0, 1, 2]

    def scene(walls):
        raw = {"particles": {"dim": dim, "l0": l0}, "domain": {"lo": [-0.1] * dim, "hi": [0.5] * dim},
               "fluid": [{"lo": [0.0] * dim, "hi": [[0.3, 0.1, 0.2][k] for k in keep]}],
               "wall": [{"type": "tank", "lo": [0.0] * dim, "hi": [[0.3, 0.1, 0.3][k] for k in keep]}] + walls}
        return scene_from_dict(raw, str(tmp_path / "s.toml"))

    sec = {"section_axis": "y", "section_at": 0.05} if dim == 2 else {}
    empty = build_particles_owned(scene([]))
    xf = empty[0][empty[1] == FLUID]
    union = np.zeros(len(xf), bool)
    for lo, hi in boxes:
        union |= np.all((xf > np.take(lo, keep)) & (xf < np.take(hi, keep)), axis=1)
    lo2, hi2 = np.take(boxes[1][0], keep), np.take(boxes[0][1], keep)
    assert np.all((xf > lo2) & (xf < hi2), axis=1).sum() > 10    # sites in the overlap
    xf = xf[~union]
    for name in ("two.stl", "inv.stl"):
        got = build_particles_owned(scene([dict({"type": "mesh", "file": name}, **sec)]))
        assert np.array_equal(got[0][got[1] == FLUID], xf), name


def test_more_messages_say_what_is_wrong(tmp_path, f64):
    """Item 16 (the rest) and item 15 (mesh scale): each bad input is refused with a message
    naming what is wrong -- a --set value names the --set, not the file; a garbage STL and a
    NaN vertex say so; a mesh in the wrong units names its span and scale; an --out the file
    system cannot hold leaves no folder; bench --json fails before the benchmark; a density
    that overflows the pressure solve is not "raise cg_max_iter"."""
    import os

    from taichi_mps.app.bench import _check_writable
    from taichi_mps.app.rundir import RunDir
    from taichi_mps.errors import RunError, UsageError
    from taichi_mps.scene.build import build

    (tmp_path / "s.toml").write_text(TINY)
    for arg, expect in (("physics.rho=-1", "expected a number > 0.0"), ("physics.nope=1", "unknown key"),
                        ("particles.dim=true", "particles.dim = true")):
        with pytest.raises(SceneError) as err:
            load_scene(tmp_path / "s.toml", [arg])
        assert str(err.value).startswith(f"--set {arg} (on {tmp_path / 's.toml'}): ") and expect in str(err.value)
        assert "True" not in str(err.value)
    r = cli(str(tmp_path / "s.toml"), "--set", "physics.rho=-1", "--no-render")     # the CLI's line
    assert r.returncode == 2 and r.stderr.startswith("error: --set physics.rho=-1 (on "), r.stderr

    base3 = TINY.replace("dim = 2", "dim = 3").replace("lo = [-0.5, -0.5]", "lo = [-0.5, -0.5, -0.5]") \
        .replace("hi = [0.8, 1.5]", "hi = [0.8, 0.8, 1.5]").replace("lo = [0.0, 0.0]", "lo = [0.0, 0.0, 0.0]") \
        .replace("hi = [0.3, 0.3]", "hi = [0.3, 0.3, 0.3]").replace("hi = [0.3, 0.4]", "hi = [0.3, 0.3, 0.4]")
    (tmp_path / "garbage.stl").write_bytes(os.urandom(3000))
    (tmp_path / "nan.stl").write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex nan 0 0\nvertex 1 0 0\n"
                                      "vertex 0 1 0\nendloop\nendfacet\nendsolid\n")
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    m.apply_translation([0.15, 0.15, 0.05])
    m.export(tmp_path / "block.stl")
    for f, extra, expect in (("garbage.stl", "", "neither a binary STL"),
                             ("nan.stl", "", "vertices with non-finite coordinates (e.g. vertex 0: [nan"),
                             ("block.stl", "scale = 1e6", "beyond the domain")):
        (tmp_path / "m.toml").write_text(base3 + f'[[wall]]\ntype = "mesh"\nfile = "{f}"\n{extra}\n')
        with pytest.raises(SceneError, match=re.escape(expect)):
            build(load_scene(tmp_path / "m.toml"))
    for out, expect in (("/".join(["d" * 200] * 21), "bytes long"), ("x" * 300, "over the 255")):
        with pytest.raises(RunError, match=expect):
            RunDir(str(tmp_path / "lo" / "a" / out)).prepare(False, False)
        assert not (tmp_path / "lo").exists()
    with pytest.raises(UsageError, match="cannot write there: .* does not exist"):
        _check_writable(str(tmp_path / "no" / "such" / "b.json"))
    r = cli("bench", "--json", str(tmp_path / "s.toml" / "b.json"))    # before any case runs
    assert r.returncode == 2 and "is not a folder" in r.stderr and "case" not in r.stdout, r.stderr
    r = cli(str(tmp_path / "s.toml"), "--set", "physics.rho=1e308", "--no-render", "--out", str(tmp_path / "rho"))
    assert r.returncode == 3 and "the pressure solve overflowed" in r.stderr and "cg_max_iter" not in r.stderr
    assert "physics.rho" in r.stderr


def test_thin_wall_numbers_and_colour_bar_ticks():
    """Item 16: two figures a message compares are printed apart (0.0999 vs 0.1, never 0.1 and
    0.1); item 17: the colour bar has round, evenly spaced ticks inside its range."""
    from taichi_mps.render.annotate import nice_ticks
    from taichi_mps.scene.build import _distinct

    assert _distinct(0.0999, 0.1) == ("0.0999", "0.1")
    assert _distinct(0.09999, 0.1) == ("0.09999", "0.1")
    assert _distinct(0.12, 0.5) == ("0.12", "0.5")
    for lo, hi in [(0.0, 1.0), (0.0, 2943.2), (-0.37, 12.1), (1e-6, 3e-6), (101325.0, 101400.0), (0.0, 0.73)]:
        t = nice_ticks(lo, hi)
        assert 3 <= len(t) <= 6 and lo - 1e-12 <= t[0] and t[-1] <= hi + 1e-9 * abs(hi)
        steps = {round(b - a, 12) for a, b in zip(t, t[1:])}
        assert len(steps) == 1
        step = steps.pop()
        mant = step / 10 ** math.floor(math.log10(step))
        assert min(abs(mant - m) for m in (1, 2, 5)) < 1e-6, (lo, hi, t)


def test_a_resume_clears_what_a_killed_writer_left(tmp_path):
    """Item 16: the hidden temporaries of an atomic write (.NAME.XXXX.tmp) and of a frame
    (.frame_NNNNN.png.tmp.png) that a SIGKILL left are removed when the folder is next
    prepared (a resume, or a new run); a stale frame temporary is never taken for a frame."""
    from taichi_mps.app.rundir import RunDir
    from taichi_mps.render.video import frame_files

    out = tmp_path / "o"
    for sub in ("checkpoints", "frames"):
        (out / sub).mkdir(parents=True)
    (out / "probes.csv").write_text("t\n0.0\n")
    stale = [out / ".probes.csv.abc123.tmp", out / "checkpoints" / ".checkpoint_000000025.npz.x1y2.tmp",
             out / "frames" / ".frame_00003.png.tmp.png"]
    kept = [out / "probes.csv", out / "frames" / "frame_00000.png"]
    for p in stale + kept[1:]:
        p.write_bytes(b"half")
    assert frame_files(str(out / "frames")) == [str(kept[1])]
    RunDir(str(out)).prepare(False, True)
    assert not [p for p in stale if p.exists()] and all(p.exists() for p in kept)


def test_sweep_takes_the_run_options(tmp_path):
    """Item 17: sweep accepts --no-render and --quiet like a run; --render gives each run its
    frames and video."""
    (tmp_path / "s.toml").write_text(TINY.replace("end_time = 0.1", "end_time = 0.02")
                                     .replace("frame_interval = 0.0", "frame_interval = 0.01\nwidth = 320\nheight = 240"))
    r = cli("sweep", str(tmp_path / "s.toml"), "--vary", "numerics.dt=1e-3", "--out", str(tmp_path / "a"),
            "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "runs of" not in r.stderr and "sweep.csv" in r.stderr
    assert not list((tmp_path / "a").glob("*/frames"))
    r = cli("sweep", str(tmp_path / "s.toml"), "--vary", "numerics.dt=2e-3", "--out", str(tmp_path / "b"),
            "--render")
    assert r.returncode == 0, r.stderr
    assert list((tmp_path / "b").glob("*/frames/frame_00000.png")) and list((tmp_path / "b").glob("*/video.mp4"))
    r = cli("sweep", str(tmp_path / "s.toml"), "--vary", "numerics.dt=2e-3", "--render", "--no-render")
    assert r.returncode == 2 and "--render and --no-render" in r.stderr
