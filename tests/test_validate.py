"""Validation claims kept from regressing (fast versions; full runs are marked slow)."""
import os

import numpy as np
import pytest

from taichi_mps.app.runner import run_quiet
from taichi_mps.validate import gradient, hydrostatic


def test_gradient_targets(tmp_path, f64):
    rep, checks = gradient.run(str(tmp_path), quick=True, plots=False)
    by = {c[0]: c for c in checks}
    assert float(by["corrected linear-field error, all particles, 2D + 3D, both arrangements"][1]) <= 1e-10
    assert float(by["standard, regular, boundary max (P)"][1]) > 0.1
    assert float(by["standard, random, interior RMS (P)"][1]) > 0.05
    assert (tmp_path / "report.md").exists() and (tmp_path / "table_1.csv").exists()


def test_corrected_gradient_converges_and_standard_does_not(f64):
    """On the perturbed arrangement the standard gradient's error stays O(1) as l0 -> 0;
    the corrected one converges at first order, so the ratio passes 10 at l0/2."""
    errs = {}
    for k in range(2):
        h = 0.33 / 2 ** k
        x = gradient.block(2, 60 * 2 ** k + 1, h, gradient.AMPLITUDE)
        for m in ("standard", "corrected"):
            err, edge, _ = gradient.errors(x, h, m)["v = cos r"]
            errs[(k, m)] = np.sqrt((err[~edge] ** 2).mean())
    assert errs[(1, "standard")] > 0.9 * errs[(0, "standard")]            # no convergence
    assert errs[(1, "corrected")] < 0.5 * errs[(0, "corrected")]          # first order
    assert errs[(1, "standard")] > 10 * errs[(1, "corrected")]


@pytest.mark.slow
@pytest.mark.parametrize("label, scene, over, depth, until", [
    ("2D", "hydrostatic_2d", [], 0.5, 1.0),
    ("3D", "hydrostatic_3d", [], 15.0, 4.0),
])
def test_default_method_is_hydrostatic(tmp_path, f64, label, scene, over, depth, until):
    sc, cols, summ = hydrostatic.run_case(scene, over + [f"run.end_time={until}"], str(tmp_path), run_quiet)
    st = hydrostatic.statistics(sc, cols, depth)
    assert summ["status"] == "completed"
    assert abs(st["mean"] - 1) < 0.03 and st["std"] < 0.03, (st["mean"], st["std"])
    assert abs(st["median_err_l0"]) < 0.5


@pytest.mark.slow
def test_full_hydrostatic_report(tmp_path, f64):
    rep, res = hydrostatic.run(str(tmp_path), run_quiet, quick=False, plots=False)
    st = res[("3D", "default")]
    # against the exact rho g (H + l0/2) at the first wall layer: the 1% target is the results
    # table's (the default reads 0.979 over 10-20 s, missed); this bounds a regression
    assert abs(st["mean"] - 1) < 0.03 and st["std"] < 0.03 and abs(st["median_err_l0"]) < 0.5


def test_vendored_lobovsky_data_match_the_shared_files():
    """The copies shipped with the package are the shared reference data, values unchanged."""
    from taichi_mps.validate import lobovsky

    base = lobovsky.validation_dir()
    if base is None or not os.path.isfile(os.path.join(base, lobovsky.PRESSURE)):
        pytest.skip("shared reference data not present on this machine")
    full = lobovsky.read_csv(os.path.join(base, lobovsky.PRESSURE))
    mine = lobovsky.read_csv(os.path.join(lobovsky.DATA, lobovsky.PRESSURE_VENDORED))
    assert all(np.array_equal(full[k], mine[k]) for k in ("T", "p_sensor1", "p_sensor2", "p_sensor3", "p_sensor4"))
    lv = lobovsky.read_csv(os.path.join(base, lobovsky.LEVELS))
    lv_mine = lobovsky.read_csv(os.path.join(lobovsky.DATA, lobovsky.LEVELS))
    assert all(np.array_equal(lv[k], lv_mine[k]) for k in lv)


@pytest.mark.slow  # long: run with -m slow (the default suite's time on 2 cores)
def test_lobovsky_targets_shipped_method(tmp_path, f64):
    """The default method (the shipped scene runs it) at l0 = 10 mm: completed without
    warnings (so no energy gain), gauge levels within the issue's 0.03 RMS of h/H before the
    reflection returns, sensor-1 impact within 7%.  The impact is one realisation of a chaotic
    event: on the lattice +2.5%, over 6 realisations (fluid moved < 1e-4 l0) +2.0 to +5.7%, in
    f32 +5.7%, with other CG tolerances up to +6.2% (docs/studies/2026-12-23-default-method.md, "The impact time is one
    realisation"), so a bound of 3% here would pass or fail by chance; the target is read on
    the realisations' mean (``validate lobovsky --realisations 6``).  The gauges move by <= 0.002
    between realisations."""
    from taichi_mps.validate import lobovsky

    rep, res = lobovsky.run(str(tmp_path), run_quiet, quick=True, plots=False, cases=["default"])
    (m,) = res.values()
    assert m["status"] == "completed"
    assert max(m["rms"].values()) <= 0.03, m["rms"]
    assert abs(m["impact_error"]) < 0.07, m["impact"]


def test_lobovsky_realisations_are_planned_and_tabled(tmp_path):
    """``--realisations N``: N more runs of the default per l0, seeds 1..N, fluid moved by
    JITTER l0, each in its own folder; their table gives each impact error, the mean, the range
    and how many lie within 3%, and the largest gauge RMS over them."""
    from taichi_mps.validate import lobovsky

    planned = lobovsky.planned_runs(str(tmp_path), quick=True, cases=["default"], realisations=2)
    assert [(case.split(" (")[0], os.path.basename(d)) for _, case, _, d in planned] == [
        ("default", "l0_0.01_default"), ("realisation 1", "l0_0.01_realisation1"),
        ("realisation 2", "l0_0.01_realisation2")]
    assert [sc.particles.jitter for _, _, sc, _ in planned] == [0.0, lobovsky.real.JITTER, lobovsky.real.JITTER]
    assert [sc.particles.seed for _, _, sc, _ in planned[1:]] == [1, 2]
    assert all(sc.numerics == planned[0][2].numerics and sc.run == planned[0][2].run for _, _, sc, _ in planned)

    def m(err, h2):
        return {"impact_error": err, "rms": {"H1": 0.01, "H2": h2, "H3": 0.02, "H4": 0.02}, "status": "completed"}

    res = {(0.01, "default (x)"): m(0.0, 0.5), (0.01, "realisation 1"): m(0.02, 0.025),
           (0.01, "realisation 2"): m(0.05, 0.027), (0.005, "realisation 1"): m(-0.01, 0.02)}
    rows = lobovsky.realisation_rows(res)
    assert rows[0] == ["0.01", "2", "+2.0% / +5.0%", "+3.5%", "+2.0% to +5.0%", "1 of 2",
                       "0.010 / 0.027 / 0.020 / 0.020", "completed"]
    assert rows[1][:6] == ["0.005", "1", "-1.0%", "-1.0%", "-1.0% to -1.0%", "1 of 1"]


@pytest.mark.slow
def test_full_lobovsky_report(tmp_path, f64):
    from taichi_mps.validate import lobovsky

    rep, res = lobovsky.run(str(tmp_path), run_quiet, quick=False, plots=False)
    for (l0, case), m in res.items():
        assert max(m["rms"].values()) < 0.1, (l0, case, m["rms"])
        if case.startswith("default"):  # the other cases are there to be compared, some diverge
            assert m["status"] == "completed", (l0, case, m["status"])
            assert max(m["rms"].values()) <= 0.03, (l0, m["rms"])
            # U on the lattice: +2.5% / +0.6% at 10 / 5 mm; realisations +2.0..+5.7% / +1.6..+2.5%
            assert abs(m["impact_error"]) < (0.07 if l0 == 0.01 else 0.03), (l0, m["impact"])
        else:
            assert abs(m["impact_error"]) < 0.05, (l0, case, m["impact"])


@pytest.mark.slow
def test_default_row_of_the_matrix(tmp_path, f64):
    """dam_break_2d as shipped (3 s): completed, no warning, E - E0 <= +1% of the releasable
    energy at every output, speed <= 2.5 sqrt(2 g H), fluid lost <= 0.5% (docs/studies/2026-12-23-default-method.md, "Energy budget")."""
    from taichi_mps.io import probes_csv
    from taichi_mps.scene.catalog import resolve_scene
    from taichi_mps.scene.schema import load_scene

    scene = load_scene(resolve_scene("dam_break_2d"), ["render.frame_interval=0.0"])
    s = run_quiet(scene, str(tmp_path / "o"))
    cols = probes_csv.read(str(tmp_path / "o" / "probes.csv"))
    assert s["status"] == "completed" and cols["t"][-1] == pytest.approx(3.0)
    assert max(cols["energy_growth"]) <= 0.01 and max(cols["speed_ratio"]) <= 2.5
    assert s["removed_particles"] <= 0.005 * s["particles"]["fluid"]


def test_spheric2_metrics_of_the_experiment_itself_are_zero():
    """The SPHERIC test 2 harness against its own reference: zero height error at every
    gauge, zero P1 peak-time error; and a run 5 cm too high has 5 cm RMS error (2 cm for
    depth gauges 2 cm low, the contiguous ones untouched)."""
    from taichi_mps.validate import spheric2

    exp = spheric2.read_csv(spheric2.reference_file())
    cols = {"t": list(exp["t_s"]), "P1": list(exp["P1_Pa"]), "energy_growth": [0.0]}
    for g, col in spheric2.GAUGES.items():
        cols[g] = list(exp[col])
    m = spheric2.metrics(cols, exp)
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in m["rms"].values())
    assert m["p1_peak_error"] == 0.0 and 0.3 < m["p1_peak_t_exp"] < 0.7
    high = dict(cols, **{g: [h + 0.05 for h in cols[g]] for g in spheric2.GAUGES})
    assert all(v == pytest.approx(0.05, rel=1e-9) for v in spheric2.metrics(high, exp)["rms"].values())
    assert m["rms_depth"] == {}
    # the equivalent-depth gauges, where the run has them, are scored on their own columns
    names = {g: g + "_d" for g in spheric2.GAUGES}
    deep = dict(cols, **{names[g]: [h - 0.02 for h in cols[g]] for g in spheric2.GAUGES})
    md = spheric2.metrics(deep, exp, names)
    assert all(v == pytest.approx(0.02, rel=1e-9) for v in md["rms_depth"].values())
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in md["rms"].values())


def test_spheric2_pairs_depth_gauges_by_level_and_position():
    """The shipped scene's depth readings pair with the gauges at their positions whatever
    they are called; a depth probe elsewhere, or a contiguous one, pairs with nothing."""
    from taichi_mps.scene.catalog import resolve_scene
    from taichi_mps.scene.schema import load_scene
    from taichi_mps.validate import spheric2

    sc = load_scene(resolve_scene("dam_break_3d"))
    assert spheric2.depth_gauges(sc) == {g: g + "_depth" for g in spheric2.GAUGES}
    depth = [p for p in sc.probe if p.level == "depth" and p.kind == "water_level"]
    depth[0].name, depth[1].level = "first", "contiguous"
    depth[2].x = [depth[2].x[0] + 0.1, depth[2].x[1]]
    got = spheric2.depth_gauges(sc)
    assert got.get("H1") == "first" and "H2" not in got and "H3" not in got and got.get("H4") == "H4_depth"


def test_spheric2_onset_timing_of_a_known_record():
    """A record whose reservoir falls as 0.55 - c t^2 and whose front passes H3 at 0.20 s and
    H2 at 0.35 s: the drop over 0.1 s is c/100 and the arrivals are the first samples above 1 cm,
    also with the levels averaged over 10 ms; the potential flow's leading-order drop (the
    series is tested in test_onset.py) lies between 5% and half of free fall for this gauge,
    1.17 H from the gate."""
    from taichi_mps.validate import spheric2

    t = np.arange(0.0, 0.6, 0.001)
    c = 1.3
    rec = {"H4": 0.55 - c * t ** 2, "H3": np.where(t >= 0.2, 0.05, 0.0), "H2": np.where(t >= 0.35, 0.05, 0.0)}
    m = spheric2.onset_timing(t, rec)
    assert m["drop"] == pytest.approx(c * 0.01, rel=1e-9)
    assert m["H3"] == pytest.approx(0.2) and m["H2"] == pytest.approx(0.35)
    averaged = spheric2.onset_timing(t, rec, mean=0.01)
    assert averaged["drop"] == pytest.approx(c * 0.01, rel=0.02)
    assert np.isnan(spheric2.arrival(t, np.zeros_like(t)))
    assert 0.05 * 9.81 * 0.01 < spheric2.potential_drop() < 0.5 * 0.5 * 9.81 * 0.01
    # Lobovsky's front: the three gauges past the gate (0.6 m), X = (x - 0.6) / 0.3, arriving in order
    front = spheric2.lobovsky_front()
    assert [x for x, _ in front] == pytest.approx([0.265 / 0.3, 0.514 / 0.3, 0.7625 / 0.3])
    assert all(0.5 < t1 < t2 < 3.0 for (_, t1), (_, t2) in zip(front, front[1:]))
    assert spheric2.froude_time(1.0) == pytest.approx(np.sqrt(9.81 / 0.55))


def test_spheric2_impact_metrics_of_the_experiment_and_a_delayed_copy(tmp_path):
    """P1's first impact of the experiment against itself: zero errors, the impact before the
    first peak; the record 30 ms late: both errors 30 ms over the measured times; the table
    has a row per run with those errors."""
    from taichi_mps.validate import spheric2
    from taichi_mps.validate.report import Report

    exp = spheric2.read_csv(spheric2.reference_file())
    same = spheric2.impact_metrics({"t": exp["t_s"], "P1": exp["P1_Pa"]}, exp)
    assert same["impact_error"] == 0.0 and same["peak_error"] == 0.0
    assert 0.3 < same["t_impact_exp"] < same["t_peak_exp"] < same["t_impact_exp"] + spheric2.PEAK_AFTER
    late = spheric2.impact_metrics({"t": exp["t_s"] + 0.03, "P1": exp["P1_Pa"]}, exp)
    assert late["impact_error"] == pytest.approx(0.03 / same["t_impact_exp"], rel=1e-9)
    assert late["peak_error"] == pytest.approx(0.03 / same["t_peak_exp"], rel=1e-9)
    rep = Report(str(tmp_path), "t")
    h2 = exp[spheric2.GAUGES["H2"]]
    runs = [("same", {"t": exp["t_s"], "P1": exp["P1_Pa"], "H2": h2}, {"status": "completed"}),
            ("late", {"t": exp["t_s"] + 0.03, "P1": exp["P1_Pa"], "H2": h2}, {"status": "completed"})]
    assert set(spheric2.impact_table(rep, runs, exp)) == {"same", "late"}
    rows = rep.tables[-1][2]
    assert [r[0] for r in rows] == ["same", "late"] and rows[0][3] == "+0.0%"
    assert rows[1][3] == f"{100 * late['impact_error']:+.1f}%"


def test_spheric2_event_delays_recover_a_known_shift():
    """The measured record itself, delayed by 0.12 s: every event's delay is +0.12 s with zero
    RMS once shifted (and a nonzero one before); undelayed, the delays are 0; a run ending
    before a window plus the largest shift has no row for it."""
    from taichi_mps.validate import spheric2

    exp = spheric2.read_csv(spheric2.reference_file())
    exp = {k: v[exp["t_s"] <= 7.0] for k, v in exp.items()}
    cols = {g: list(exp[col]) for g, col in spheric2.GAUGES.items()}
    same = spheric2.lags(dict(cols, t=list(exp["t_s"])), exp)
    assert len(same) == len(spheric2.EVENTS) and all(row[4] == 0.0 and row[6] == 0.0 for row in same)
    late = spheric2.lags(dict(cols, t=list(exp["t_s"] + 0.12)), exp)
    assert [row[4] for row in late] == pytest.approx([0.12] * len(spheric2.EVENTS), abs=1e-9)
    assert all(row[6] < 1e-9 < row[5] for row in late)
    short = {k: v[: np.searchsorted(exp["t_s"], 3.0)] for k, v in cols.items()}
    assert [row[0] for row in spheric2.lags(dict(short, t=list(exp["t_s"][:len(short["H1"])])), exp)] == ["H4"]


def test_spheric2_lattice_study_takes_the_finest_run_as_reference():
    """Three 'runs' made of the measured record, the coarse ones delayed by 0.2 and 0.1 s: the
    finest (whatever its place in the list) is the reference; each coarser run's delays against
    it are its own delay, with zero RMS once shifted; every run's delay against the experiment
    is its delay; the reference itself has no delays against itself."""
    from taichi_mps.validate import spheric2

    exp = spheric2.read_csv(spheric2.reference_file())
    exp = {k: v[exp["t_s"] <= 7.0] for k, v in exp.items()}

    def run(delay):
        return dict({g: list(exp[col]) for g, col in spheric2.GAUGES.items()}, t=list(exp["t_s"] + delay))

    res = spheric2.lattice_delays([(0.025, run(0.1)), (0.0125, run(0.0)), (0.05, run(0.2))], exp)
    assert set(res) == {0.05, 0.025, 0.0125} and "lags_fine" not in res[0.0125]
    for l0, delay in ((0.05, 0.2), (0.025, 0.1)):
        rows = res[l0]["lags_fine"]
        assert len(rows) == len(spheric2.EVENTS)
        assert [r[4] for r in rows] == pytest.approx([delay] * len(rows), abs=1e-9)
        assert all(r[6] < 1e-9 < r[5] for r in rows)
        assert all(v > 0.0 for v in res[l0]["rms_fine"].values())
        assert [r[4] for r in res[l0]["lags_exp"]] == pytest.approx([delay] * len(rows), abs=1e-9)
    # a delay at an end of the searched range is only a bound
    lo, hi = spheric2.LAG_RANGE
    assert spheric2.delay_text(lo).startswith("<=") and spheric2.delay_text(hi).startswith(">=")
    assert spheric2.delay_text(0.2) == "+0.200"


def test_spheric2_3d_resolutions_are_planned_and_timed_against_the_finest(tmp_path):
    """``--l0-3d``: each other spacing is one more 3D run (the shipped one runs once, whatever
    the list holds), the finest started first; its figures: metrics against the experiment and
    the delays of the coarser runs against the finest, as the lattice study's."""
    from taichi_mps.validate import spheric2

    planned = spheric2.planned_runs(str(tmp_path), quick=True, l0_3d=(0.05, 0.025, 0.0125))
    runs3d = [(l0, sc, os.path.basename(d)) for kind, l0, sc, d in planned if kind == "3d"]
    assert [(l0, d) for l0, _, d in runs3d] == [(0.0125, "run_l0_0.0125"), (0.025, "run_l0_0.025"), (0.05, "run")]
    assert all(sc.particles.l0 == l0 and sc.run.end_time == 1.0 and sc.render.frame_interval == 0.0
               for l0, sc, _ in runs3d)
    planned = spheric2.planned_runs(str(tmp_path), quick=True)
    assert [r[0] for r in planned] == ["3d", "2d", "2d", "impact", "impact"]
    impact = [(l0, sc, os.path.basename(d)) for kind, l0, sc, d in planned if kind == "impact"]
    assert [(l0, d) for l0, _, d in impact] == [(0.0125, "impact_2d_l0_0.0125"), (0.025, "impact_2d_l0_0.025")]
    assert all(sc.name == spheric2.IMPACT_2D and sc.particles.l0 == l0 and sc.run.end_time == 1.0
               and sc.run.output_interval == spheric2.IMPACT_OUTPUT and sc.particles.jitter == 0.0
               and sc.render.frame_interval == 0.0 for l0, sc, _ in impact)
    planned = spheric2.planned_runs(str(tmp_path), quick=True, realisations=2)
    reals = [(l0, sc, os.path.basename(d)) for kind, l0, sc, d in planned if kind == "impact realisation"]
    assert [(l0, d) for l0, _, d in reals] == [
        (0.0125, "impact_2d_l0_0.0125_realisation1"), (0.0125, "impact_2d_l0_0.0125_realisation2"),
        (0.025, "impact_2d_l0_0.025_realisation1"), (0.025, "impact_2d_l0_0.025_realisation2")]
    assert [sc.particles.seed for _, sc, _ in reals] == [1, 2, 1, 2]
    assert all(sc.particles.jitter == spheric2.real.JITTER and sc.run.end_time == spheric2.IMPACT_END
               and sc.run.output_interval == spheric2.IMPACT_OUTPUT for _, sc, _ in reals)
    rows = spheric2.realisation_rows([(0.0125, {"impact_error": 0.08, "peak_error": 0.04}, "completed"),
                                      (0.0125, {"impact_error": 0.06, "peak_error": 0.10}, "completed"),
                                      (0.025, {"impact_error": 0.12, "peak_error": float("nan")}, "diverged")])
    assert rows == [["0.025", "1", "+12.0%", "+12.0%", "+12.0% to +12.0%", "0 of 1", "none", "—", "—", "0 of 1",
                     "diverged"],
                    ["0.0125", "2", "+8.0% / +6.0%", "+7.0%", "+6.0% to +8.0%", "0 of 2", "+4.0% / +10.0%",
                     "+7.0%", "+4.0% to +10.0%", "1 of 2", "completed"]]

    exp = spheric2.read_csv(spheric2.reference_file())
    exp = {k: v[exp["t_s"] <= 7.0] for k, v in exp.items()}

    def run(delay):
        cols = dict({g: list(exp[col]) for g, col in spheric2.GAUGES.items()}, t=list(exp["t_s"] + delay))
        return dict(cols, P1=list(exp["P1_Pa"]), energy_growth=[0.0])

    res = spheric2.resolution_metrics([(0.05, None, "a", run(0.2), {"status": "completed"}),
                                       (0.025, None, "b", run(0.0), {"status": "diverged"})], exp)
    assert res[0.025]["status"] == "diverged" and "lags_fine" not in res[0.025]
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in res[0.025]["rms"].values())
    assert [r[4] for r in res[0.05]["lags_fine"]] == pytest.approx([0.2] * len(spheric2.EVENTS), abs=1e-9)
    assert res[0.05]["p1_peak_error"] == pytest.approx(0.2 / res[0.05]["p1_peak_t_exp"], rel=1e-6)


def test_frames_change_no_step(tmp_path, f64):
    """What spheric2's reuse relies on (REUSE_IGNORE holds ``render``): a run drawing frames,
    at times that are no output times, writes the same probes.csv as one drawing none."""
    from taichi_mps.app.runner import Runner
    from taichi_mps.render import make_renderer
    from taichi_mps.scene.schema import load_scene

    from helpers import tiny

    path = tiny(tmp_path)
    quiet = load_scene(path, [])
    run_quiet(quiet, str(tmp_path / "plain"))
    drawn = load_scene(path, ["render.frame_interval=0.015", "render.width=320", "render.height=240",
                              "render.video=none"])
    out = str(tmp_path / "frames")
    Runner(drawn, out, quiet=True, renderer_factory=lambda cap: make_renderer(drawn, out, "raster", cap)).execute()
    assert len(os.listdir(os.path.join(out, "frames"))) == 7  # t = 0, 0.015, ..., 0.09
    assert (tmp_path / "plain" / "probes.csv").read_bytes() == (tmp_path / "frames" / "probes.csv").read_bytes()


def test_spheric2_first_peak_is_the_impact_not_a_later_spike():
    """P1's first peak is the impact's (within 0.05 s of the first crossing of 0.3 of the
    measured maximum), not a larger single-sample spike later in the first second; a record
    late by 0.05 s has a first-peak error of 0.05 s over the measured time."""
    from taichi_mps.validate import spheric2

    exp = spheric2.read_csv(spheric2.reference_file())
    t = np.round(np.arange(0.0, 1.2, 0.01), 10)
    p = 8000.0 * np.exp(-((t - 0.46) / 0.02) ** 2)
    p[60] = 60000.0  # t = 0.60
    cols = {"t": list(t), "P1": list(p), "energy_growth": [0.0]}
    for g, col in spheric2.GAUGES.items():
        cols[g] = list(np.interp(t, exp["t_s"], exp[col]))
    m = spheric2.metrics(cols, exp)
    assert m["p1_peak_t"] == pytest.approx(0.46) and m["p1_max_t"] == pytest.approx(0.60)
    late = {"t": list(exp["t_s"] + 0.05), "P1": list(exp["P1_Pa"]), "energy_growth": [0.0],
            **{g: list(exp[col]) for g, col in spheric2.GAUGES.items()}}
    ml = spheric2.metrics(late, exp)
    assert ml["p1_peak_error"] == pytest.approx(0.05 / ml["p1_peak_t_exp"], rel=1e-6)


def test_dambreak_front_error_of_the_experiment_itself_is_zero():
    from taichi_mps.validate import dambreak

    L = 0.146
    for label, (T, Z) in dambreak.reference().items():
        t = T / np.sqrt(2 * dambreak.G / L)
        rms, mx, n = dambreak.front_errors(t, Z * L, (T, Z), L, 4.0)
        assert rms == pytest.approx(0.0, abs=1e-12) and n == int((Z < 3.8).sum()) > 3, label
        rms, mx, n = dambreak.front_errors(t, (Z + 0.1) * L, (T, Z), L, 4.0)
        assert rms == pytest.approx(0.1, rel=1e-9) and mx == pytest.approx(0.1, rel=1e-9)


def test_quick_dambreak_report(tmp_path, f64):
    from taichi_mps.validate import dambreak

    rep, m = dambreak.run(str(tmp_path), run_quiet, quick=True, plots=False)
    assert m["status"] == "completed" and m["energy_growth_max"] <= 0.01 and m["lost"] == 0
    # the quick run (L/10, 0.5 s) covers the experiment's points up to T = 5.8
    assert all(n >= 4 for per in m["front"].values() for (_, _, n) in per.values())
    assert all(rms < 0.6 for per in m["front"].values() for (rms, _, _) in per.values())
    assert (tmp_path / "report.md").exists()


def test_vendored_spheric2_data_match_the_shared_file():
    from taichi_mps.validate import spheric2

    base = spheric2.validation_dir()
    if base is None or not os.path.isfile(os.path.join(base, spheric2.FILE)):
        pytest.skip("shared reference data not present on this machine")
    full = spheric2.read_csv(os.path.join(base, spheric2.FILE))
    mine = spheric2.read_csv(os.path.join(spheric2.DATA, spheric2.FILE + ".gz"))
    assert all(np.array_equal(full[k], mine[k]) for k in full)


@pytest.mark.slow
def test_full_forces_report(tmp_path, f64):
    """validate forces at its full resolutions: every run completes; with the hydrostatic
    field prescribed every load is within 1% of its analytic value (the simulated loads are
    reported, docs/studies/2026-12-23-default-method.md, "Loads on solids")."""
    from taichi_mps.validate import forces

    rep, res = forces.run(str(tmp_path), run_quiet, quick=False)
    for key, r in res.items():
        assert r["status"] in ("completed", "completed_with_warnings"), (key, r["status"])
        if key[0] != "momentum":
            assert abs(r["prescribed"] - r["reference"]) <= 0.01 * r["scale"] or "sphere" in key[0], key


def test_validate_writes_the_one_results_table(tmp_path, f64):
    """validate CASE writes <out>/README.md: one line per headline figure of the case, linked to
    its report, with the target and whether it is met; a later case keeps the earlier's rows,
    and running a case again replaces its own."""
    from taichi_mps.app import validate_cmd
    from taichi_mps.validate import summary

    out = tmp_path / "v"
    assert validate_cmd.main(["gradient", "--quick", "--out", str(out)]) == 0
    text = (out / "README.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| [`gradient` --quick](gradient/report.md)"))
    assert "<= 1e-10" in row and row.endswith("| met |"), row
    assert (out / "gradient" / "report.md").is_file()
    fake = summary.rows("onset", [("ref", "metric", "0.1", "<= 1", True)], quick=False)
    summary.write(str(out), {"onset": fake}, validate_cmd.CASES[:-1])
    text = (out / "README.md").read_text()
    assert text.count("| [`gradient`") == 1 and fake[0] in text
    assert text.index("gradient") < text.index("[`onset`")     # in the cases' order
    summary.write(str(out), {"onset": []}, validate_cmd.CASES[:-1])
    assert "[`onset`" not in (out / "README.md").read_text()
