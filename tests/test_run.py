"""Running scenes: output files, checkpoint/resume, overwrite refusal."""
import json
import os

import numpy as np
import pytest

from taichi_mps.scene.catalog import resolve_scene
from taichi_mps.scene.schema import load_scene
from taichi_mps.io import probes_csv
from taichi_mps.io.vtk import read_pvd, read_vtp
from taichi_mps.app.runner import Runner, RunError

from helpers import cli

SUMMARY_KEYS = {"scene", "status", "arch", "precision", "taichi_version", "particles", "steps",
                "simulated_time", "wall_time_s", "particle_steps_per_s", "cg_iterations",
                "unconverged_solves", "removed_particles", "probes", "config"}


def test_cli_run_writes_documented_outputs(tmp_path):
    out = tmp_path / "run"
    res = cli("hydrostatic_2d", "--end-time", "0.1", "--no-render", "--out", str(out),
              "--set", "run.snapshot_interval=0.05", "--set", "run.output_interval=0.02")
    assert res.returncode == 0, res.stderr
    cols = probes_csv.read(out / "probes.csv")
    assert list(cols)[:7] == list(probes_csv.BASE_COLUMNS)
    assert {"p_bottom", "surface_height", "surface_median", "fluid_count"} <= set(cols)
    assert cols["t"] == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08, 0.1], abs=1e-9)
    assert all(n == 400 for n in cols["n_fluid"]) and cols["n_removed"][-1] == 0
    # the bottom pressure is already hydrostatic (rho g (H + l0/2) = 5027.6 Pa at the first
    # wall layer) within a few percent
    assert abs(np.mean(cols["p_bottom"][1:]) / 5027.625 - 1) < 0.05
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert s["status"] == "completed" and s["particles"] == {"fluid": 400, "wall": 144, "dummy": 160, "total": 704}
    assert s["probes"]["p_bottom"]["reference"] == 5027.625
    from taichi_mps.solver.settings import Numerics

    assert s["config"]["numerics"]["source"] == Numerics().source  # the resolved default is recorded
    # 544 fluid + wall particles: auto keeps Jacobi; the list is not rebuilt every step
    assert s["config"]["numerics"]["preconditioner"] == "auto" and s["preconditioner"] == "jacobi"
    assert 1 <= s["neighbour_list_builds"] < 2 * s["steps"]
    series = read_pvd(out / "particles" / "particles.pvd")
    assert [t for t, _ in series] == pytest.approx([0.0, 0.05, 0.1], abs=1e-9)
    data = read_vtp(series[-1][1])
    assert data["Points"].shape == (704, 3)
    assert {"velocity", "pressure", "number_density", "kind"} <= set(data)
    assert np.bincount(data["kind"]).tolist() == [400, 144, 160]
    assert data["pressure"].max() > 4000


def test_existing_run_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    res = cli("hydrostatic_2d", "--end-time", "0.01", "--no-render", "--out", str(out))
    assert res.returncode == 2 and "--overwrite" in res.stderr
    assert (out / "summary.json").read_text() == "{}"


def small_dam_break(**over):
    sets = ["particles.l0=0.0146", "run.output_interval=0.01"] + [f"{k}={v}" for k, v in over.items()]
    return load_scene(resolve_scene("dam_break_2d"), sets)


def test_resume_continues_the_same_trajectory(tmp_path, f64):
    # uninterrupted: 0.15 s with a checkpoint every 0.1 s
    a = Runner(small_dam_break(), str(tmp_path / "a"), quiet=True, checkpoint_every=0.1, end_time=0.15)
    a.execute()
    ref = a.sim.to_numpy()
    ckpts = sorted(os.listdir(tmp_path / "a" / "checkpoints"))
    first = tmp_path / "a" / "checkpoints" / ckpts[0]
    # resumed from the 0.1 s checkpoint in another folder
    b = Runner(small_dam_break(), str(tmp_path / "b"), quiet=True, resume=str(first), end_time=0.15)
    assert b.sim.time == pytest.approx(0.1, abs=2e-3)
    steps_after = a.sim.steps - b.sim.steps
    assert steps_after >= 50  # the comparison covers at least 50 steps
    b.execute()
    got = b.sim.to_numpy()
    assert b.sim.steps == a.sim.steps
    l0 = 0.0146
    assert np.abs(got["x"] - ref["x"]).max() <= 1e-8 * l0
    assert np.array_equal(got["kind"], ref["kind"])
    from taichi_mps.scene.build import build_particles

    start = build_particles(small_dam_break())[0]
    assert np.abs(ref["x"][: len(start)] - start).max() > 5 * l0  # the column really collapsed


def test_resume_rejects_wrong_checkpoint(tmp_path, f64):
    with pytest.raises(RunError, match="no checkpoints"):
        Runner(small_dam_break(), str(tmp_path / "c"), resume=str(tmp_path))
