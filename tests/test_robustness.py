"""Failures are caught, explained and leave usable outputs (exit 3); bad input never crashes."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from taichi_mps.io import checkpoint, probes_csv

from helpers import ROOT, TINY, cli, summary, tiny

def test_absurd_dt_stops_with_status_3_and_a_readable_checkpoint(tmp_path):
    out = tmp_path / "o"
    res = cli(str(tiny(tmp_path)), "--out", str(out), "--set", "numerics.dt=0.2", "--set", "numerics.courant=0",
              "--no-render")
    assert res.returncode == 3, res.stderr
    s = summary(out)
    assert s["status"] == "diverged" and "Courant" in s["reason"] and "likely fix" in s["reason"]
    assert "last good checkpoint" in res.stderr and "Traceback" not in res.stderr
    ck = checkpoint.load(s["last_checkpoint"])
    assert ck["steps"] == s["steps"] and np.all(np.isfinite(ck["x"])) and np.all(np.isfinite(ck["p"]))
    assert probes_csv.read(out / "probes.csv")["t"][0] == 0.0


def test_non_converging_solver_stops(tmp_path):
    out = tmp_path / "o"
    res = cli(str(tiny(tmp_path)), "--out", str(out), "--set", "numerics.cg_max_iter=1", "--no-render")
    assert res.returncode == 3, res.stderr
    s = summary(out)
    assert "did not converge in 5 consecutive steps" in s["reason"]
    assert s["steps"] == 4  # the fifth failing step is undone: the last good state is step 4


def test_warn_policy_keeps_running(tmp_path):
    out = tmp_path / "o"
    res = cli(str(tiny(tmp_path)), "--out", str(out), "--set", "numerics.cg_max_iter=1",
              "--set", "health.cg=warn", "--no-render", "--end-time", "0.02")
    assert res.returncode == 0, res.stderr
    s = summary(out)
    assert s["status"] == "completed_with_warnings" and s["unconverged_solves"] == 10
    assert len(s["warnings"]) == 1 and "did not converge" in s["warnings"][0]


def test_collapsing_adaptive_dt_is_a_divergence(tmp_path):
    # velocities so large that the Courant-limited dt falls below 1e-3 of numerics.dt
    scene = tiny(tmp_path, "\n[[fluid]]\nlo = [0.5, 0.0]\nhi = [0.6, 0.1]\nvelocity = [0.0, 1.0e5]\n")
    out = tmp_path / "o"
    res = cli(str(scene), "--out", str(out), "--no-render", "--set", "numerics.courant=0.2")
    assert res.returncode == 3, res.stderr
    assert "time step collapsed" in summary(out)["reason"]


def test_splash_out_of_the_domain_is_counted_then_stops(tmp_path):
    # a block thrown upwards out of an open domain: removals are counted, then the run stops
    extra = "\n[[fluid]]\nlo = [0.5, 0.0]\nhi = [0.7, 0.2]\nvelocity = [0.0, 30.0]\n"
    scene = tiny(tmp_path, extra.replace("[[fluid]]", "[[fluid]]"))
    out = tmp_path / "o"
    res = cli(str(scene), "--out", str(out), "--no-render", "--set", "health.courant_limit=100",
              "--set", "health.max_move=100")
    assert res.returncode == 3, res.stderr
    s = summary(out)
    assert "lost" in s["reason"] and s["removed_particles"] > 0.01 * s["particles"]["fluid"]
    # with the limit raised, the same run completes and reports every removal
    out2 = tmp_path / "o2"
    res = cli(str(scene), "--out", str(out2), "--no-render", "--set", "health.courant_limit=100",
              "--set", "health.max_move=100", "--set", "health.lost_fraction=1.0")
    assert res.returncode == 0, res.stderr
    s2 = summary(out2)
    assert s2["removed_particles"] == 16  # the whole thrown block (4 x 4) left the domain
    assert probes_csv.read(out2 / "probes.csv")["n_removed"][-1] == 16


def test_particle_driven_into_a_wall_is_removed_as_leaked(f64):
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.scene.build import build_particles, solid_regions, solver_params
    from taichi_mps.solver.simulation import Simulation
    from taichi_mps.state import FLUID, REMOVED

    import pathlib, tempfile

    with tempfile.TemporaryDirectory() as d:
        scene = load_scene(tiny(pathlib.Path(d)))
    x, kind, v = build_particles(scene)
    fluid = np.flatnonzero(kind == FLUID)
    v[fluid[0]] = [-60.0, 0.0]  # 0.12 m in one 2 ms step: 0.095 m deep into the 0.2 m wall shell
    v[fluid[1]] = [-20.0, 0.0]  # 0.04 m: 0.015 m past the face, less than l0 = 0.05 m
    # without the collision model, which (at the default 0.8 l0) would reverse the first
    # particle among the wall particles before the leak check sees it
    params = solver_params(scene).with_(collision=False)
    sim = Simulation(x, kind, params, scene.domain.lo, scene.domain.hi, v=v, solids=solid_regions(scene))
    info = sim.step(2e-3)
    k = sim.state.kind.to_numpy()
    assert info.health.leaked >= 1 and k[fluid[0]] == REMOVED
    assert k[fluid[1]] == FLUID  # pressed against the wall, not through it: kept
    assert sim.removed == info.removed >= 1


def test_memory_estimate_refuses_huge_scene(tmp_path):
    res = cli(str(tiny(tmp_path)), "--out", str(tmp_path / "o"), "--set", "particles.l0=0.00002",
              "--set", "fluid.0.hi=[0.3,0.3]", "--set", "wall.0.hi=[0.3,0.4]", "--no-render", timeout=120)
    # 225 million fluid particles: refused before anything is built, with the estimate
    assert res.returncode == 2, res.stderr[-500:]
    assert "GiB of memory" in res.stderr and "Traceback" not in res.stderr


def test_same_scene_gives_identical_probes(tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"o{k}"
        res = cli("dam_break_2d", "--out", str(out), "--no-render", "--end-time", "0.05",
                  "--set", "particles.l0=0.0146", "--set", "run.output_interval=0.005")
        assert res.returncode == 0, res.stderr
        outs.append((out / "probes.csv").read_text())
    assert outs[0] == outs[1]  # bit-for-bit: fixed-order neighbour sums and chunked reductions


def test_particle_count_is_exact(tmp_path, f64):
    """Exact for boxes and tanks; a mesh solid is sampled, not counted ahead (its particles
    come on top of the count)."""
    from taichi_mps.scene.catalog import scenes_dir
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.scene.build import build_particles_owned, count_particles

    for path in sorted(scenes_dir().glob("*.toml")) + [tiny(tmp_path)]:
        scene = load_scene(path)
        x, kind, v, owner = build_particles_owned(scene)
        meshes = [i for i, w in enumerate(scene.wall) if w.type == "mesh"]
        sampled = int(np.isin(owner, meshes).sum())
        assert count_particles(scene) == len(x) - sampled, path


def test_ctrl_c_flushes_and_exits_130(tmp_path):
    out = tmp_path / "o"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "taichi_mps", str(tiny(tmp_path)), "--out", str(out),
                             "--no-render", "--end-time", "100"], stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 240
    while time.time() < deadline and not (out / "probes.csv").exists():
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-800:]
    s = summary(out)
    assert s["status"] == "interrupted" and "--resume" in err
    assert checkpoint.load(s["last_checkpoint"])["steps"] == s["steps"] > 0


def rss_kib():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])


@pytest.mark.slow  # long: run with -m slow (the default suite's time on 2 cores)
def test_memory_stays_flat_over_a_long_run(tmp_path, f64):
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.app.runner import Runner

    scene = load_scene(tiny(tmp_path), ["run.output_interval=0.002", "run.end_time=2.6",
                                        "particles.l0=0.1", "fluid.0.hi=[0.3,0.3]", "wall.0.hi=[0.3,0.4]"])
    r = Runner(scene, str(tmp_path / "o"), quiet=True)
    marks = {}
    steps_at = {200: None, 1300: None}
    sim = r.sim
    orig = sim.step

    def step(dt=None, timer=None):
        info = orig(dt, timer)
        if sim.steps in steps_at:
            marks[sim.steps] = rss_kib()
        return info

    sim.step = step
    r.execute()
    assert set(marks) == {200, 1300}
    assert marks[1300] <= 1.05 * marks[200], marks


@pytest.mark.slow  # long: run with -m slow (the default suite's time on 2 cores)
def test_many_simulations_do_not_leak(f64):
    """Each simulation reserves ~280 MB of fields (capacity 300k); dropping it frees them.

    What stays is Taichi's compiled code (~15-20 MB per instance, measured), not fields."""
    import gc

    from helpers import tank_2d
    from taichi_mps.solver.simulation import Simulation

    x, kind, p, lo, hi = tank_2d(l0=0.05)
    sim = Simulation(x, kind, p, lo, hi, capacity=300_000)
    sim.step(1e-3)
    del sim
    gc.collect()
    before = rss_kib()
    for k in range(4):
        sim = Simulation(x, kind, p, lo, hi, capacity=300_000)
        sim.step(1e-3)
        if k % 2:
            sim.release()  # explicit release and plain garbage collection both free the fields
        del sim
        gc.collect()
    grown = (rss_kib() - before) / 1024
    assert grown < 150, f"RSS grew {grown:.0f} MB over 4 simulations (leaked fields: ~1,100 MB)"


SCENE_KEYS = ["numerics.dt", "numerics.source", "numerics.beta", "particles.l0", "particles.dim",
              "fluid.0.hi", "fluid.0.lo", "wall.0.type", "domain.hi", "run.end_time", "numerics.gamma",
              "numerics.cg_max_iter", "probe", "numerics.courant", "numerics.sorce", "render.width"]


VALID_SETS = [("numerics.source", "pnd"), ("numerics.source", "divergence"), ("numerics.dt", 1e-3),
              ("numerics.collision", True), ("fluid.0.hi", [0.2, 0.2]), ("numerics.courant", 0.2),
              ("numerics.pressure_gradient", "standard"), ("numerics.gamma", 0.1), ("physics.nu", 0.0),
              ("numerics.method", "classical")]


def _values():
    from hypothesis import strategies as st

    finite = st.floats(allow_nan=True, allow_infinity=True, width=64)
    return st.one_of(st.integers(-10**12, 10**12), finite, st.text(max_size=12), st.booleans(),
                     st.lists(finite, max_size=4), st.lists(st.integers(-5, 5), max_size=4),
                     st.just([]), st.just({}))


def _mutated_scene(data):
    import tomllib  # noqa: F401  (py>=3.11; tomli otherwise, as the package)
    from hypothesis import strategies as st

    lines = TINY.strip().splitlines()
    how = data.draw(st.sampled_from(["set", "set", "valid", "valid", "delete_line", "bytes", "duplicate"]))
    if how == "valid":
        return TINY.encode(), [data.draw(st.sampled_from(VALID_SETS))]
    if how == "delete_line":
        i = data.draw(st.integers(0, len(lines) - 1))
        return ("\n".join(lines[:i] + lines[i + 1:]) + "\n").encode(), []
    if how == "duplicate":
        i = data.draw(st.integers(0, len(lines) - 1))
        return ("\n".join(lines[: i + 1] + lines[i:]) + "\n").encode(), []
    if how == "bytes":
        raw = bytearray(TINY.encode())
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        return bytes(raw), []
    key = data.draw(st.sampled_from(SCENE_KEYS))
    val = data.draw(_values())
    return TINY.encode(), [(key, val)]


def _toml_literal(v):
    import math

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{}"
    raise TypeError(v)


@pytest.mark.slow  # long: run with -m slow (the default suite's time on 2 cores)
def test_fuzzed_scenes_exit_2_or_run(tmp_path, f64):
    """Random and mutated scene files: a message and status 2, or a successful short run."""
    pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from taichi_mps.app.cli import main

    counter = {"n": 0, "ran": 0, "rejected": 0}

    @settings(max_examples=20, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def check(data):
        raw, sets = _mutated_scene(data)
        counter["n"] += 1
        d = tmp_path / f"case{counter['n']}"
        d.mkdir()
        path = d / "scene.toml"
        path.write_bytes(raw)
        args = [str(path), "--out", str(d / "o"), "--no-render", "--quiet", "--end-time", "0.004"]
        for k, v in sets:
            args += ["--set", f"{k}={_toml_literal(v)}"]
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(args)
        text = err.getvalue()
        assert "Traceback" not in text
        if code == 2:
            assert text.startswith("error: ") and len(text) > 10
            counter["rejected"] += 1
            counter.setdefault("msgs", []).append(text[:150])
        else:
            assert code in (0, 3), (code, text)
            assert (d / "o" / "summary.json").exists()
            counter["ran"] += 1

    check()
    print("fuzz:", {k: v for k, v in counter.items() if k != "msgs"})
    assert counter["rejected"] > 5 and counter["ran"] >= 3, counter.get("msgs", [])[:8]
