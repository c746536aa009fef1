"""``python -m taichi_mps bench``: a tiny case runs and writes the documented JSON.

Timing itself is never asserted; the smoke test checks the table's keys, the phase
accounting and that a benchmark step is a normal step (same particles as ``Simulation``).
"""
import json

import pytest

import numpy as np

from taichi_mps.app import bench
from taichi_mps.solver.simulation import Simulation


def test_bench_tiny_case_writes_json(tmp_path, f64, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--case", "mpsbasic_2d:0.05", "--method", "classical", "--steps", "3", "--warmup", "1",
                       "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "mpsbasic_2d" in table and "p-steps/s" in table
    data = json.loads(out.read_text())
    assert {"cpu", "cores", "threads", "arch", "precision", "taichi"} <= set(data["machine"])
    assert data["machine"]["threads"] >= 1
    (case,) = data["cases"]
    for key in ("case", "l0", "particles", "steps", "ms_per_step", "particle_steps_per_s",
                "cg_iterations_mean", "cg_iterations_max", "ms_per_cg_iteration", "phases_ms",
                "peak_rss_bytes", "field_bytes_per_particle", "particles_by_kind", "preconditioner",
                "list_builds_per_step", "launches_per_step", "host_accesses_per_step"):
        assert key in case, key
    assert case["launches_per_step"] >= 10 and case["host_accesses_per_step"] >= 1
    assert case["case"] == "mpsbasic_2d" and case["l0"] == 0.05 and case["steps"] == 3
    assert case["method"] == "classical" and case["dt"] == 2e-3
    assert case["particles"] == sum(case["particles_by_kind"].values())
    assert set(case["phases_ms"]) == set(bench.PHASES)
    assert case["cg_iterations_mean"] > 0 and case["unconverged"] == 0
    # the phases account for the step (the rest is Python between them)
    assert sum(case["phases_ms"].values()) <= case["ms_per_step"] * 1.001
    assert sum(case["phases_ms"].values()) > 0.5 * case["ms_per_step"]


def test_launch_counter_counts_launches_and_element_accesses_while_entered(f64):
    import taichi as ti

    f = ti.field(float, shape=4)

    @ti.kernel
    def bump():
        for i in range(4):
            f[i] += 1.0

    with bench.LaunchCounter() as lc:
        assert lc.available
        for _ in range(3):
            bump()
        f[1] = 5.0
        assert f[0] == 3.0 and f[1] == 5.0
    bump()
    _ = f[2]
    # 3 launches; 1 write and 2 reads; nothing after the exit
    assert lc.counts == {"launches": 3, "accesses": 3}


def test_bench_case_is_a_normal_run(f64):
    """The timer only synchronises: a benchmarked trajectory equals a plain one bit for bit."""
    (case,) = bench.select(["mpsbasic_2d:0.05"])
    x, kind, p, lo, hi = case.make()
    a, b = Simulation(x, kind, p, lo, hi), Simulation(x, kind, p, lo, hi)
    timer = bench.PhaseTimer()
    for _ in range(5):
        a.step(timer=timer)
        b.step()
    assert np.array_equal(a.state.x.to_numpy(), b.state.x.to_numpy())
    assert np.array_equal(a.state.p.to_numpy(), b.state.p.to_numpy())


def test_bench_times_each_method_on_the_same_particles(f64):
    """Without --method every case runs as the default and the classical preset, on the same
    fluid (the walls' dummy layers follow each method's largest radius); the classical one is
    the preset's method."""
    from taichi_mps.state import FLUID

    cases = bench.select(["mpsbasic_2d:0.05"], ["default", "classical"])
    assert [c.method for c in cases] == ["default", "classical"]
    (xa, ka, pa, _, _), (xb, kb, pb, _, _) = (c.make() for c in cases)
    assert np.array_equal(xa[ka == FLUID], xb[kb == FLUID])
    assert (pa.method, pa.source, pa.shifting) == ("default", "mixed", True)
    assert (pb.method, pb.source, pb.shifting, pb.re_nd_ratio) == ("classical", "pnd", False, 3.1)


# the classical method's run is the long one; the default suite keeps the package default's
@pytest.mark.parametrize("method", ["default", pytest.param("classical", marks=pytest.mark.slow)])
def test_every_timed_method_survives_its_benchmark(tmp_path, method, f64):
    """bench --check: MPS-Basic's dam break at its own l0 = 0.025 m and dt, 2 s (the surge, its
    run-up on the far wall and the plunging reflected wave), completes with no health warning:
    the energy never rises by 1% of what the fluid can release, no particle passes 2.5 sqrt(2gH)."""
    out = tmp_path / "check.json"
    assert bench.main(["--case", "mpsbasic_2d:0.025", "--method", method, "--check", "2.0",
                       "--out", str(tmp_path / "runs"), "--json", str(out)]) == 0
    (r,) = json.loads(out.read_text())["cases"]
    assert r["status"] == "completed" and r["warnings"] == [], r
    assert r["end_time"] == 2.0 and r["steps"] >= 2000
    assert r["max_energy_growth"] < 0.01 and r["max_speed_ratio"] < 2.5
