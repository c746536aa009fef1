"""``sweep``: a 2 x 2 product of tiny runs on the local pool and on a Dask LocalCluster,
--resume after an interrupted run, a bad value failing up front, sweep.csv's columns."""
import csv
import json
import os

import pytest
from helpers import cli, tiny

from taichi_mps.app import sweep
from taichi_mps.app.runner import run_quiet

PROBE = """
[[probe]]
name = "p_bottom"
kind = "pressure"
position = [0.15, -0.025]
reference = 2943.0
"""


def _rows(out):
    with open(os.path.join(out, "sweep.csv")) as fh:
        return list(csv.DictReader(fh))


def test_values_split_names_and_combinations():
    assert sweep.split_values('0.01,0.005') == ["0.01", "0.005"]
    assert sweep.split_values('[0.0, -9.81],[0.0, -1.0]') == ["[0.0, -9.81]", "[0.0, -1.0]"]
    varies = [("particles.l0", ["0.05", "0.025"]), ("numerics.source", ["pnd", "mixed"])]
    assert len(sweep.combinations(varies)) == 4
    assert sweep.combinations(varies, zipped=True) == [[("particles.l0", "0.05"), ("numerics.source", "pnd")],
                                                        [("particles.l0", "0.025"), ("numerics.source", "mixed")]]
    assert sweep.run_name([("particles.l0", "0.05"), ("numerics.source", '"pnd"')]) == "l0=0.05_source=pnd"
    assert sweep.observed_order([0.1, 0.05, 0.025], [0.4, 0.1, 0.025]) == pytest.approx(2.0)


def test_local_sweep_2x2_and_resume(tmp_path):
    """Four runs, two at a time; then one of them made to look killed at a checkpoint, and
    --resume: the finished runs are skipped, the interrupted one resumes and completes."""
    scene = tiny(tmp_path, PROBE)
    out = tmp_path / "sw"
    args = ["sweep", str(scene), "--vary", "particles.l0=0.05,0.025", "--vary", "numerics.source=pnd,mixed",
            "--jobs", "2", "--end-time", "0.04", "--set", "run.checkpoint_interval=0.01", "--out", str(out)]
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    rows = _rows(out)
    assert [row["run"] for row in rows] == ["l0=0.05_source=pnd", "l0=0.05_source=mixed",
                                            "l0=0.025_source=pnd", "l0=0.025_source=mixed"]
    header = list(rows[0])
    assert header[:len(sweep.BASE_COLUMNS)] == list(sweep.BASE_COLUMNS)
    assert header[len(sweep.BASE_COLUMNS):len(sweep.BASE_COLUMNS) + 2] == ["particles.l0", "numerics.source"]
    for c in ("p_bottom_final", "p_bottom_mean", "p_bottom_min", "p_bottom_max", "p_bottom_ref_error"):
        assert c in header
    for row in rows:
        assert row["status"] == "completed" and float(row["simulated_time"]) == pytest.approx(0.04)
        run = json.loads((out / row["run"] / "summary.json").read_text())
        assert run["config"]["particles"]["l0"] == float(row["particles.l0"])
        assert run["config"]["numerics"]["source"] == row["numerics.source"]
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["jobs"] == 2 and len(meta["runs"]) == 4 and "particles.l0" in meta["observed_order"]
    assert (out / "plots" / "probe_p_bottom.png").is_file()
    # the last run as if killed after its 0.02 s checkpoint
    run = out / rows[-1]["run"]
    summ = json.loads((run / "summary.json").read_text())
    summ["status"] = "interrupted"
    (run / "summary.json").write_text(json.dumps(summ))
    for ck in sorted((run / "checkpoints").glob("*.npz"))[2:]:
        ck.unlink()
    stamp = (out / rows[0]["run"] / "summary.json").stat().st_mtime_ns
    r = cli(*args, "--resume")
    assert r.returncode == 0, r.stderr
    assert (out / rows[0]["run"] / "summary.json").stat().st_mtime_ns == stamp  # skipped
    after = json.loads((run / "summary.json").read_text())
    assert after["status"] == "completed" and after["resumed_from"] and after["simulated_time"] == pytest.approx(0.04)
    assert {row["status"] for row in _rows(out)} == {"completed"}


def test_bad_value_fails_the_sweep_up_front(tmp_path):
    scene = tiny(tmp_path)
    out = tmp_path / "sw"
    r = cli("sweep", str(scene), "--vary", "numerics.source=pnd,bogus", "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "sweep combination numerics.source=bogus" in r.stderr and "expected one of" in r.stderr
    assert not out.exists()
    r = cli("sweep", str(scene), "--vary", "particles.l0=0.05", "--vary", "numerics.source=pnd,mixed", "--zip",
            "--out", str(out))
    assert r.returncode == 2 and "--zip" in r.stderr


@pytest.mark.slow  # suite time: the local sweeps above cover the sweep logic; this, the scheduler hand-off
def test_sweep_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    scene = tiny(tmp_path, PROBE)
    out = tmp_path / "sw"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        r = cli("sweep", str(scene), "--vary", "particles.l0=0.05,0.025", "--end-time", "0.04",
                "--scheduler", cluster.scheduler_address, "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = _rows(out)
    assert len(rows) == 2 and {row["status"] for row in rows} == {"completed"}
    assert json.loads((out / "sweep.json").read_text())["scheduler"].startswith("tcp://127.0.0.1")


def test_validate_prefetch_runs_planned_scenes_in_parallel_processes(tmp_path):
    """``validate --jobs``: the planned runs of a harness run in spawned processes, and the
    harness then finds them finished (runs.finished) instead of running them again; with
    reuse, a run of another configuration in a folder is moved aside, not overwritten."""
    from taichi_mps.app.validate_cmd import prefetch
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.validate.runs import finished

    scene = tiny(tmp_path, PROBE)
    planned = [(load_scene(scene, [f"particles.l0={l0}", "run.end_time=0.02"]), str(tmp_path / f"r{k}"))
               for k, l0 in enumerate((0.05, 0.025))]
    prefetch(planned, 2, "cpu", "f64")
    for sc, d in planned:
        summ = finished(sc, d, ("source_path", "health"))
        assert summ is not None and summ["status"] == "completed"
    # with reuse, as the harness's run_scene: a run of another configuration is kept aside
    other = [(load_scene(scene, ["particles.l0=0.025", "run.end_time=0.02"]), planned[0][1])]
    prefetch(other, 1, "cpu", "f64", reuse=True)
    assert finished(*other[0]) is not None
    assert finished(planned[0][0], planned[0][1] + ".stale") is not None


def test_reuse_keeps_a_run_of_another_configuration_aside(tmp_path, f64):
    """validate --reuse: a finished run with another configuration is moved to <dir>.stale
    (then .stale-2) with its files intact, not overwritten by the new run."""
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.validate.runs import run_scene

    scene = tiny(tmp_path, PROBE)
    d = tmp_path / "run"
    runs = []

    def execute(sc, out):
        runs.append(out)
        return run_quiet(sc, out)

    for k, l0 in enumerate((0.05, 0.05, 0.025, 0.05)):
        run_scene(load_scene(scene, [f"particles.l0={l0}", "run.end_time=0.02"]), str(d), execute, reuse=True)
    assert len(runs) == 3  # the second is read back
    old = json.loads((tmp_path / "run.stale" / "summary.json").read_text())
    assert old["config"]["particles"]["l0"] == 0.05 and (tmp_path / "run.stale" / "probes.csv").is_file()
    assert json.loads((tmp_path / "run.stale-2" / "summary.json").read_text())["config"]["particles"]["l0"] == 0.025
    assert json.loads((d / "summary.json").read_text())["config"]["particles"]["l0"] == 0.05
