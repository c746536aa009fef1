"""SPHERIC test 2 (Issa & Violeau 2006): the MARIN 3D dam break with a box obstacle of
Kleefsman et al. (2005, J. Comput. Phys. 206:363-393), against the measured water heights
H1-H4 and the pressures P1, P3 on the obstacle's front face.

Gauge naming is Kleefsman's (H1 x = 0.496 m, H2 0.992, H3 1.488, H4 2.638 in the reservoir);
the raw file's H1/H3 columns are swapped with respect to it (see the data file's header).
Metrics over 0 <= t <= 6 s (or the run's end): RMS error of each water height [m] (the
contiguous column of :mod:`taichi_mps.scene.probes`; where the scene reads a gauge's position
as the equivalent depth too, a second water_level probe with level "depth" there, that reading's
too, reported beside it); the time
of P1's first peak in the run and in the experiment, and its relative error; the run's largest
energy growth.  P1's first peak is the largest P1 within PEAK_AFTER = 0.05 s of the impact, the
first sample above 0.3 of the measured maximum over t <= 1 s (the experiment's rise takes
0.02 s).  The largest P1 over t <= 1 s (``p1_max_t``, the definition before) is kept beside it:
on finer lattices it lands on a later single-sample spike (l0 = 2.5 cm: 57 kPa at 0.60 s
against the impact's 9.5 kPa at 0.46 s), which is no first peak.

Event timing (:func:`lags`): for each event of EVENTS (a gauge and a window of the
experiment's time), the delay tau of the run -- the shift, on a 5 ms grid over LAG_RANGE, that
minimises the RMS of h_run(t + tau) - h_exp(t) over the window -- and the RMS without and with
it.  It separates a late arrival from a wrong height: the reservoir's first drop (H4) and the
bores reflected from the left wall, which pass H3 at ~2.1 s and H4 at ~2.7 s and return from
the right wall past H3 and H2 at ~4.6 s.

Lattice study (:func:`lattice_delays`): the shipped ``spheric2_2d`` -- the same tank,
reservoir and gauges in 2D, without the obstacle -- at l0 = 5, 2.5, 1.25 and 0.625 cm
(STUDY_L0), each coarser run's event delays against the finest run (the same :func:`lags`, the
finest run in the experiment's place) and every run's against the experiment.  The 2D section is not the
experiment's flow (no obstacle, no third dimension): what it measures is how much of a delay the
lattice alone makes, at a cost the 3D case cannot afford by default (3D at 2.5 cm: 42k fluid
particles, 96 min to 6 s on two cores here).

Onset (:func:`onset_timing`): how the delay starts.  The reservoir gauge H4's drop over the
first EARLY_T = 0.1 s, against the released column's potential flow at t = 0+ at leading order
(1/2 |a_y| t^2 at H4 on the still surface, :func:`taichi_mps.validate.onset.potential_flow`
for the experiment's reservoir, RESERVOIR and DEPTH0, the data file's header), and the front's
arrival at H3 and H2 (0.5 and 1.0 m from the gate: the first sample above ARRIVAL), for every
run and the experiment (its heights as EARLY_MEAN means, the raw samples being noisy to a few
mm).

First impact (:func:`impact_metrics`): the shipped ``spheric2_2d_box`` -- the 2D section through
the box's centre plane, with the box and the face's sensors -- at IMPACT_L0 to 1 s: P1's first
impact and first peak beside the 3D runs'.  The surge's first impact on the face is plane until
the flow turns round the box, so the 2D section measures how P1's timing depends on the lattice
at spacings the 3D case cannot afford here.  These runs are read every IMPACT_OUTPUT = 2 ms (the
scene's 10 ms output is half the 21 ms that the target's 5% of 0.415 s allows);
``realisations``: that many more of each, to IMPACT_END, with the fluid moved by
:mod:`.realisations`, and a table of the spread of P1's impact and first peak over them
(:func:`realisation_rows`).

3D resolutions (``l0_3d``, ``validate spheric2 --l0-3d``): the 3D case again at other lattice
spacings, beside the shipped one; each run's metrics against the experiment, and each coarser
run's event delays against the finest 3D run (:func:`lattice_delays` on the 3D runs).
"""
import os

import numpy as np

from ..scene.catalog import resolve_scene
from ..scene.probes import DEPTH_SUPPORT
from ..scene.schema import load_scene
from . import lobovsky
from . import realisations as real
from .lobovsky import read_csv, validation_dir
from .onset import G, potential_flow
from .report import Report
from .sensors import HEADERS as SENSOR_HEADERS
from .sensors import first_above, first_impact
from .sensors import rows as sensor_table
from .runs import max_energy_growth, run_scene

FILE = "spheric_test2_kleefsman2005_marin_exp.csv"
DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
# Kleefsman's gauge -> the column of the raw file
GAUGES = {"H1": "H3_orig_x0.496_m", "H2": "H2_orig_x0.992_m", "H3": "H1_orig_x1.488_m", "H4": "H4_orig_x2.638_m"}
T_END = 6.0
SENSORS = ("P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8")
# the experiment's reservoir (x from the gate to the back wall) and still-water depth [m]
RESERVOIR = (1.992, 3.22)
DEPTH0 = 0.55
GAUGE_X = {"H1": 0.496, "H2": 0.992, "H3": 1.488, "H4": 2.638}
EARLY_T = 0.1
EARLY_MEAN = 0.01
ARRIVAL = 0.01
ARRIVAL_GAUGES = ("H3", "H2")
SENSOR_MIN_PEAK = 1000.0
IMPACT_WINDOW = 1.0
IMPACT_FRACTION = 0.3
PEAK_AFTER = 0.05
EVENTS = (("H4", 0.0, 0.5, "reservoir drop"), ("H3", 1.8, 2.6, "bore back from the left wall"),
          ("H4", 2.4, 3.6, "the same bore at H4"), ("H3", 4.2, 5.2, "bore back from the right wall"),
          ("H2", 4.2, 5.2, "the same bore at H2"))
LAG_RANGE = (-0.1, 0.5)
LAG_STEP = 0.005
STUDY_2D = "spheric2_2d"
# the finest is the study's reference; listed finest first, so that ``validate --jobs`` starts
# the longest run first
STUDY_L0 = (0.00625, 0.0125, 0.025, 0.05)
STUDY_L0_QUICK = (0.025, 0.05)
# the first-impact study: the 2D section through the box, finest first (as STUDY_L0)
IMPACT_2D = "spheric2_2d_box"
IMPACT_L0 = (0.00625, 0.0125, 0.025)
IMPACT_L0_QUICK = (0.0125, 0.025)
IMPACT_OUTPUT = 0.002
IMPACT_END = 0.6
# configuration keys a reused run may differ in (runs.finished): ``render`` decides which frames
# are drawn, never the steps (frames are drawn at the first step past each frame time,
# tests/test_validate.py), so a run made with frames by ``python -m taichi_mps dam_break_3d`` serves
REUSE_IGNORE = ("source_path", "render")


def reference_file():
    base = validation_dir()
    if base is not None and os.path.isfile(os.path.join(base, FILE)):
        return os.path.join(base, FILE)
    return os.path.join(DATA, FILE + ".gz")


def window_max(t, p):
    """Time of the largest value within the first impact window (t <= IMPACT_WINDOW)."""
    t, p = np.asarray(t), np.asarray(p)
    sel = t <= IMPACT_WINDOW
    return float(t[sel][np.argmax(p[sel])]) if sel.any() else float("nan")


def rms_error(t, h, at, ref):
    """RMS of the run's record h(t), interpolated at the times ``at``, against ``ref``."""
    sim = np.interp(at, np.asarray(t, float), np.asarray(h, float))
    return float(np.sqrt(((sim - ref) ** 2).mean()))


def delay_text(tau):
    """A delay for the tables; one at an end of LAG_RANGE is only a bound ("<= -0.100")."""
    if tau <= LAG_RANGE[0] + 1e-9:
        return f"<= {LAG_RANGE[0]:+.3f}"
    if tau >= LAG_RANGE[1] - 1e-9:
        return f">= {LAG_RANGE[1]:+.3f}"
    return f"{tau:+.3f}"


def lags(cols, exp):
    """[(gauge, t0, t1, label, tau [s], rms, rms at tau)] for the EVENTS the run covers
    (its end at least LAG_RANGE[1] past the window's)."""
    t = np.asarray(cols["t"], float)
    shifts = np.round(np.arange(LAG_RANGE[0], LAG_RANGE[1] + LAG_STEP / 2, LAG_STEP), 6)
    out = []
    for g, t0, t1, label in EVENTS:
        if t[-1] < t1 + LAG_RANGE[1]:
            continue
        sel = (exp["t_s"] >= t0) & (exp["t_s"] <= t1)
        te, he = exp["t_s"][sel], exp[GAUGES[g]][sel]
        h = np.asarray(cols[g], float)
        rms = [rms_error(t, h, te + tau, he) for tau in shifts]
        k = int(np.argmin(rms))
        out.append((g, t0, t1, label, float(shifts[k]), rms_error(t, h, te, he), rms[k]))
    return out


def depth_gauges(scene):
    """{gauge: probe name} of the scene's equivalent-depth readings of the gauges: each
    water_level probe with level "depth" at the position of a gauge (a water_level probe named
    as in GAUGES, level "contiguous", which the targets use); none for a record without its
    scene (None)."""
    levels = [p for p in scene.probe if p.kind == "water_level"] if scene is not None else []
    out = {}
    for g in GAUGES:
        ref = [p for p in levels if p.name == g and p.level == "contiguous"]
        for p in levels:
            if ref and p.level == "depth" and np.allclose(p.x, ref[0].x):
                out[g] = p.name
    return out


def metrics(cols, exp, depth=None):
    """RMS height errors [m] per gauge over t <= min(T_END, run end), P1 peak times; ``depth``:
    {gauge: column} of the run's equivalent-depth readings (:func:`depth_gauges`), scored beside."""
    t = np.asarray(cols["t"], float)
    end = min(T_END, float(t[-1]))
    sel = exp["t_s"] <= end
    rms, rms_depth = {}, {}
    for g, col in GAUGES.items():
        rms[g] = rms_error(t, cols[g], exp["t_s"][sel], exp[col][sel])
        if depth and g in depth:
            rms_depth[g] = rms_error(t, cols[depth[g]], exp["t_s"][sel], exp[col][sel])
    p1 = impact_metrics(cols, exp)
    return {"rms": rms, "rms_depth": rms_depth, "end": end, "p1_peak_t": p1["t_peak"],
            "p1_peak_t_exp": p1["t_peak_exp"], "p1_peak_error": p1["peak_error"], "p1_peak": float(np.max(cols["P1"])),
            "p1_max_t": window_max(t, cols["P1"]), "p1_max_t_exp": window_max(exp["t_s"], exp["P1_Pa"]),
            "energy_growth_max": max_energy_growth(cols), "lags": lags(cols, exp)}


def _level_at(t, h, at, mean=0.0):
    """h at time ``at``: interpolated, or the mean over [at - mean/2, at + mean/2] (clipped at 0)."""
    t, h = np.asarray(t, float), np.asarray(h, float)
    if mean <= 0:
        return float(np.interp(at, t, h))
    sel = (t >= at - mean / 2) & (t <= at + mean / 2)
    return float(h[sel].mean())


def arrival(t, h, level=ARRIVAL):
    """The first time h exceeds ``level`` (NaN if never)."""
    return first_above(t, h, level)


def onset_timing(t, heights, mean=0.0):
    """{"drop": H4's fall over the first EARLY_T [m], gauge: arrival time [s] for
    ARRIVAL_GAUGES}; ``heights``: {gauge: h(t)}; ``mean``: average the levels over that window
    (the experiment's raw samples)."""
    h4 = heights["H4"]
    out = {"drop": _level_at(t, h4, 0.0 if mean <= 0 else mean / 2, mean) - _level_at(t, h4, EARLY_T, mean)}
    out.update({g: arrival(t, heights[g]) for g in ARRIVAL_GAUGES})
    return out


def potential_drop(at=EARLY_T):
    """H4's fall by time ``at`` at leading order in the released reservoir's t = 0+ potential
    flow, 1/2 |a_y| at^2 [m]."""
    length = RESERVOIR[1] - RESERVOIR[0]
    a_y = potential_flow(np.array([GAUGE_X["H4"] - RESERVOIR[0]]), np.array([DEPTH0]), DEPTH0, length)[2][0]
    return 0.5 * abs(a_y) * at ** 2


def froude_time(t):
    """t sqrt(g / DEPTH0): the experiment's time in the Froude scaling of its column."""
    return np.asarray(t, float) * np.sqrt(G / DEPTH0)


def lobovsky_front():
    """[(X, T)]: the front's arrival at Lobovsky et al.'s (2014) water-level gauges downstream of
    their gate (X: distance from the gate / H; T = t sqrt(g/H); arrival: the first sample of the
    series :mod:`.lobovsky` compares above ARRIVAL / DEPTH0 of H, this harness's level in the
    same scaling), the gauge positions and the gate from the shipped ``lobovsky_2014`` scene."""
    sc = load_scene(resolve_scene("lobovsky_2014"))
    gate = max(f.hi[0] for f in sc.fluid)
    at = {p.name: p.x[0] for p in sc.probe if p.kind == "water_level"}
    levels = read_csv(lobovsky.reference_files()[0])
    out = []
    for g, col in lobovsky.GAUGES.items():
        if at[g] > gate:
            out.append(((at[g] - gate) / lobovsky.H, arrival(levels["T"], levels[col], ARRIVAL / DEPTH0)))
    return sorted(out)


def onset_table(rep, runs, exp):
    """The onset table: the experiment, the potential flow's leading order, then ``runs``
    [(label, probes.csv columns)]; returns {label: onset_timing}."""
    out = {"experiment": onset_timing(exp["t_s"], {g: exp[c] for g, c in GAUGES.items()}, EARLY_MEAN)}
    for label, cols in runs:
        out[label] = onset_timing(cols["t"], {g: cols[g] for g in GAUGES})
    rows = [[label, f"{1000 * v['drop']:.1f}"] + [f"{v[g]:.3f}" for g in ARRIVAL_GAUGES]
            + [f"{froude_time(v[g]):.3f}" for g in ARRIVAL_GAUGES] for label, v in out.items()]
    rows.insert(1, ["potential flow, t = 0+ (leading order)", f"{1000 * potential_drop():.1f}"]
                + [""] * (2 * len(ARRIVAL_GAUGES)))
    front = lobovsky_front()
    xs = {g: (RESERVOIR[0] - GAUGE_X[g]) / DEPTH0 for g in ARRIVAL_GAUGES}
    fx, ft = [f[0] for f in front], [f[1] for f in front]
    out["lobovsky_T"] = {g: float(np.interp(xs[g], fx, ft)) for g in ARRIVAL_GAUGES}
    rows.append(["Lobovsky et al. 2014 (H = 0.3 m), interpolated at the same X = distance / H", ""]
                + [""] * len(ARRIVAL_GAUGES) + [f"{out['lobovsky_T'][g]:.3f}" for g in ARRIVAL_GAUGES])
    rep.table(f"Onset: H4's drop over the first {EARLY_T:g} s [mm] and the front's arrival (first reading above "
              f"{ARRIVAL:g} m) at " + " and ".join(f"{g} ({GAUGE_X[g]:g} m, X = {xs[g]:.3f})" for g in ARRIVAL_GAUGES)
              + f", in s and in T = t sqrt(g/H); the experiment's levels as {1000 * EARLY_MEAN:g} ms means; "
              "Lobovsky's measured front (" + ", ".join(f"X = {x:.3f} at T = {t:.3f}" for x, t in front)
              + f", arrival at {ARRIVAL / DEPTH0:.4f} H) interpolated for comparison",
              ["run", "H4 drop [mm]"] + [f"{g} arrival [s]" for g in ARRIVAL_GAUGES]
              + [f"{g} arrival T" for g in ARRIVAL_GAUGES], rows)
    return out


def impact_metrics(cols, exp):
    """P1's first impact in a run and in the experiment (:func:`.sensors.first_impact` at
    IMPACT_FRACTION of the measured maximum over t <= IMPACT_WINDOW; the first peak within
    PEAK_AFTER of it): {"t_impact", "t_impact_exp", "impact_error", "t_peak", "t_peak_exp",
    "peak_error"} (errors relative to the experiment's times)."""
    thr = IMPACT_FRACTION * float(np.max(exp["P1_Pa"][exp["t_s"] <= IMPACT_WINDOW]))
    e = first_impact(exp["t_s"], exp["P1_Pa"], thr, 0.0, PEAK_AFTER)
    r = first_impact(cols["t"], cols["P1"], thr, 0.0, PEAK_AFTER)
    return {"t_impact": r["t_impact"], "t_impact_exp": e["t_impact"],
            "impact_error": (r["t_impact"] - e["t_impact"]) / e["t_impact"], "t_peak": r["t_peak"],
            "t_peak_exp": e["t_peak"], "peak_error": (r["t_peak"] - e["t_peak"]) / e["t_peak"]}


def _impact_row(label, m, cols, summ):
    return [label, summ["status"], f"{m['t_impact']:.3f}", f"{100 * m['impact_error']:+.1f}%",
            f"{m['t_peak']:.3f}", f"{100 * m['peak_error']:+.1f}%", f"{arrival(cols['t'], cols['H2']):.3f}"]


def realisation_rows(runs):
    """One row per l0 (coarse to fine) over ``runs`` [(l0, impact_metrics, status)]: P1's impact
    and first-peak errors, each, their mean and range and how many lie within the target's 5%."""
    rows = []
    for l0, group in real.by_l0(runs):
        rows.append([f"{l0:g}", str(len(group))] + real.spread_cells([m["impact_error"] for _, m, _ in group], 0.05)
                    + real.spread_cells([m["peak_error"] for _, m, _ in group], 0.05)
                    + [", ".join(sorted({st for _, _, st in group}))])
    return rows


def impact_table(rep, runs, exp):
    """The first-impact table over ``runs`` [(label, probes.csv columns, summary)]; returns
    {label: impact_metrics}."""
    out = {label: impact_metrics(cols, exp) for label, cols, _ in runs}
    first = next(iter(out.values())) if out else None
    rep.table("First impact on the box face, P1 (z = 0.021 m): the first sample above "
              f"{IMPACT_FRACTION:g} of the measured maximum (t <= {IMPACT_WINDOW:g} s) and the largest P1 within "
              f"{PEAK_AFTER:g} s of it, against the experiment's "
              + (f"{first['t_impact_exp']:.3f} s and {first['t_peak_exp']:.3f} s" if first else "")
              + f"; the 3D runs (read every 0.01 s) and `{IMPACT_2D}` (the 2D section through the box's centre "
              f"plane, read every {1000 * IMPACT_OUTPUT:g} ms)",
              ["run", "status", "P1 impact [s]", "error", "P1 first peak [s]", "error", "H2 arrival [s]"],
              [_impact_row(label, out[label], cols, summ) for label, cols, summ in runs])
    return out


def planned_runs(out_dir, quick=False, l0_3d=(), realisations=0, sets=()):
    """(kind, l0, scene, run folder) of every run of the report, kind "3d" (the case: the
    shipped scene into ``run``, then each other spacing of ``l0_3d`` into ``run_l0_<l0>``) or
    "2d" (the lattice study) or "impact" (the first-impact study, the scene's own 1 s), in the
    order ``validate --jobs`` starts them: the finest 3D run first (the longest), then the
    shipped one, then the lattice study finest first, then the impact study finest first, then
    its ``realisations`` (kind "impact realisation", seeds 1.., finest first); ``sets``: further
    scene overrides of every run."""
    sets = list(sets)
    end = 1.0 if quick else T_END
    shipped = load_scene(resolve_scene("dam_break_3d"), [f"run.end_time={end}"] + sets)
    extra = sorted({float(l0) for l0 in l0_3d} - {shipped.particles.l0})
    out = [("3d", l0, load_scene(resolve_scene("dam_break_3d"), [f"particles.l0={l0!r}", f"run.end_time={end}"] + sets),
            os.path.join(out_dir, f"run_l0_{l0:g}")) for l0 in extra]
    out.append(("3d", shipped.particles.l0, shipped, os.path.join(out_dir, "run")))
    for l0 in STUDY_L0_QUICK if quick else STUDY_L0:
        out.append(("2d", l0, load_scene(resolve_scene(STUDY_2D), [f"particles.l0={l0}", f"run.end_time={end}"] + sets),
                    os.path.join(out_dir, f"lattice_2d_l0_{l0:g}")))
    impact_l0 = IMPACT_L0_QUICK if quick else IMPACT_L0

    def impact(l0, *more):
        return load_scene(resolve_scene(IMPACT_2D), [f"particles.l0={l0}", f"run.output_interval={IMPACT_OUTPUT}",
                                                     *more, *sets])

    for l0 in impact_l0:
        out.append(("impact", l0, impact(l0), os.path.join(out_dir, f"impact_2d_l0_{l0:g}")))
    for l0 in impact_l0:
        for k in range(1, realisations + 1):
            out.append((f"impact {real.LABEL}", l0, impact(l0, f"run.end_time={IMPACT_END}", *real.overrides(k)),
                        os.path.join(out_dir, f"impact_2d_l0_{l0:g}_{real.LABEL}{k}")))
    for _, _, sc, _ in out:
        sc.render.frame_interval = 0.0
    return out


def as_reference(cols):
    """A run's probes.csv columns in the experiment's layout (``t_s`` and the raw file's gauge
    columns), so that :func:`lags` and :func:`rms_error` can take it as the reference."""
    ref = {"t_s": np.asarray(cols["t"], float)}
    for g, col in GAUGES.items():
        ref[col] = np.asarray(cols[g], float)
    return ref


def lattice_delays(runs, exp):
    """The lattice study's figures. ``runs``: [(l0, probes.csv columns)], any order; the finest
    is the reference.  Returns {l0: {"lags_fine": lags against the finest run (coarser runs
    only), "rms_fine": {gauge: RMS against the finest over its whole record}, "lags_exp": lags
    against the experiment}}."""
    runs = sorted(runs, key=lambda r: -r[0])
    fine_l0, fine = runs[-1]
    ref = as_reference(fine)
    out = {}
    for l0, cols in runs:
        row = {"lags_exp": lags(cols, exp)}
        if l0 != fine_l0:
            t = np.asarray(cols["t"], float)
            sel = ref["t_s"] <= t[-1]
            row["lags_fine"] = lags(cols, ref)
            row["rms_fine"] = {g: rms_error(t, cols[g], ref["t_s"][sel], ref[col][sel]) for g, col in GAUGES.items()}
        out[l0] = row
    return out


def run(out_dir, execute, quick=False, plots=True, reuse=False, l0_3d=(), realisations=0, sets=()):
    """``execute(scene, run_dir) -> summary`` runs the case (see :mod:`taichi_mps.validate`);
    ``l0_3d``: other lattice spacings [m] at which to run the 3D case too; ``realisations``: of
    each first-impact run (module docstring)."""
    rep = Report(out_dir, "SPHERIC test 2 (Kleefsman et al. 2005), 3D dam break with obstacle")
    ref = reference_file()
    exp = read_csv(ref)
    planned = planned_runs(out_dir, quick, l0_3d, realisations, sets)
    cases = [(l0, sc, d) for kind, l0, sc, d in planned if kind == "3d"]
    shipped_l0, scene, run_dir = cases[-1]
    rep.text(f"Reference data: `{ref}`. Shipped scene `dam_break_3d` (l0 = {shipped_l0:g} m), the package default "
             f"method{' with ' + ', '.join(sets) if sets else ''}.")
    cols, summ = run_scene(scene, run_dir, execute, reuse=reuse, ignore=REUSE_IGNORE)
    depth = depth_gauges(scene)
    m = metrics(cols, exp, depth)
    m["status"] = summ["status"]
    rep.table(f"Water heights (RMS error over 0-{m['end']:.3g} s) and P1's first peak",
              ["status", "t end [s]"] + [f"{g} RMS [m]" for g in GAUGES]
              + ["P1 first peak t [s]", "measured [s]", "error", "P1 max t <= 1 s [s]", "measured [s]",
                 "energy growth max"],
              [[summ["status"], f"{float(cols['t'][-1]):.3f}"] + [f"{m['rms'][g]:.4f}" for g in GAUGES]
               + [f"{m['p1_peak_t']:.3f}", f"{m['p1_peak_t_exp']:.3f}", f"{100 * m['p1_peak_error']:+.1f}%",
                  f"{m['p1_max_t']:.3f}", f"{m['p1_max_t_exp']:.3f}",
                  f"{100 * m['energy_growth_max']:+.2f}%"]])
    if m["rms_depth"]:
        rep.table("The same gauges read as the equivalent depth (the water's volume per unit plan area "
                  f"within {DEPTH_SUPPORT:g} l0, probes {', '.join(depth.values())}): RMS error [m] over the same window, beside "
                  "the contiguous column's above (the targets' reading)",
                  [f"{g} RMS [m]" for g in m["rms_depth"]] + [f"{g} contiguous [m]" for g in m["rms_depth"]],
                  [[f"{m['rms_depth'][g]:.4f}" for g in m["rms_depth"]] + [f"{m['rms'][g]:.4f}" for g in m["rms_depth"]]])
    if m["lags"]:
        rep.table("Event timing: the run's delay tau, the shift that best matches the measured height "
                  "in the window (h_run(t + tau) against h_exp(t), 5 ms steps), and the height RMS "
                  "without and with it",
                  ["gauge", "window [s]", "event", "delay [s]", "RMS [m]", "RMS shifted [m]"],
                  [[g, f"{t0:g}-{t1:g}", label, delay_text(tau), f"{r0:.4f}", f"{r1:.4f}"]
                   for g, t0, t1, label, tau, r0, r1 in m["lags"]])
    peaks = {n: float(np.max(exp[f"{n}_Pa"][exp["t_s"] <= IMPACT_WINDOW])) for n in SENSORS if n in cols}
    # a sensor the first surge barely loads (the box's top: below 100 Pa, the noise level) has
    # no first impact to compare
    names = [n for n, v in peaks.items() if v > SENSOR_MIN_PEAK]
    quiet = [f"{n} ({v:.0f} Pa)" for n, v in peaks.items() if v <= SENSOR_MIN_PEAK]
    exp_s, sim_s = {}, {}
    for n in names:
        thr = IMPACT_FRACTION * peaks[n]
        exp_s[n] = first_impact(exp["t_s"], exp[f"{n}_Pa"], thr, 0.05, 0.25)
        sim_s[n] = first_impact(cols["t"], cols[n], thr, 0.05, 0.25)
    m["sensors"] = sim_s
    rep.table("Pressure sensors (9 mm round, area-averaged) against the experiment, t [s], p [Pa]: impact = "
              "first t with p above 0.3 of the measured first-window maximum; peak over the 0.25 s after it; "
              "impulse = int p dt [Pa s] over [impact - 0.05, impact + 0.25]; probes.csv samples every output "
              "interval (0.01 s). Not compared, their measured maximum over the first second below "
              f"{SENSOR_MIN_PEAK:.0f} Pa: " + (", ".join(quiet) or "none") + ".",
              SENSOR_HEADERS, sensor_table(names, sim_s, exp_s))
    resolutions = [(shipped_l0, scene, run_dir, cols, summ)]
    for l0, sc, d in cases[:-1]:
        resolutions.append((l0, sc, d) + run_scene(sc, d, execute, reuse=reuse, ignore=REUSE_IGNORE))
    resolutions.sort(key=lambda r: -r[0])  # coarse to fine
    if len(resolutions) > 1:
        m["resolutions_3d"] = resolution_metrics(resolutions, exp)
        resolution_tables(rep, resolutions, m["resolutions_3d"])
    def runs_of(kind):
        """(l0, scene, folder, probes.csv columns, summary) of the planned runs of ``kind``, coarse to fine."""
        return [(l0, sc, d) + run_scene(sc, d, execute, reuse=reuse, ignore=REUSE_IGNORE)
                for k, l0, sc, d in sorted(planned, key=lambda r: -r[1]) if k == kind]

    study = runs_of("2d")
    m["lattice_2d"] = lattice_delays([(l0, c) for l0, _, _, c, _ in study], exp)
    lattice_tables(rep, study, m["lattice_2d"])
    impact = runs_of("impact")
    m["impact_2d"] = impact_table(rep, [(f"3D, l0 = {l0:g} m", c, sm) for l0, _, _, c, sm in resolutions]
                                  + [(f"{IMPACT_2D}, l0 = {l0:g} m", c, sm) for l0, _, _, c, sm in impact], exp)
    reals = runs_of(f"impact {real.LABEL}")
    if reals:
        m["impact_realisations"] = [(l0, impact_metrics(c, exp), sm["status"]) for l0, _, _, c, sm in reals]
        e = m["impact_realisations"][0][1]
        rep.table(f"P1's first impact and first peak over realisations of `{IMPACT_2D}` (every fluid particle "
                  f"moved by up to {real.JITTER:g} l0, particles.jitter; to {IMPACT_END:g} s, read every "
                  f"{1000 * IMPACT_OUTPUT:g} ms): errors against the experiment's {e['t_impact_exp']:.3f} s and "
                  f"{e['t_peak_exp']:.3f} s",
                  ["l0", "runs", "impact error, each", "mean", "range", "within 5%",
                   "first peak error, each", "mean", "range", "within 5%", "status"],
                  realisation_rows(m["impact_realisations"]))
    m["onset"] = onset_table(rep, [(f"3D, l0 = {l0:g} m", c) for l0, _, _, c, _ in resolutions]
                             + [(f"{STUDY_2D}, l0 = {l0:g} m", c) for l0, _, _, c, _ in study], exp)
    if plots:
        plot(rep, [(f"l0 = {l0:g} m" if len(resolutions) > 1 else "taichi_mps", c)
                   for l0, _, _, c, _ in resolutions], exp)
        plot_lattice(rep, study, exp)
    rep.write()
    return rep, m


def resolution_metrics(resolutions, exp):
    """The 3D case at several lattice spacings (``resolutions``: (l0, scene, folder, probes.csv
    columns, summary), any order): {l0: :func:`metrics` against the experiment plus the run's
    status, and :func:`lattice_delays`' figures with the finest 3D run as the reference}."""
    delays = lattice_delays([(r[0], r[3]) for r in resolutions], exp)
    out = {}
    for l0, sc, _, cols, summ in resolutions:
        out[l0] = dict(metrics(cols, exp, depth_gauges(sc)), **delays[l0], status=summ["status"])
    return out


def resolution_tables(rep, resolutions, res):
    """The 3D resolution study's two tables (``resolutions`` coarse to fine): each run against
    the experiment, and the event delays."""
    fine = resolutions[-1][0]
    rep.text(f"**3D resolutions**: the case at {len(resolutions)} lattice spacings, each against the "
             f"experiment, and each coarser run's event delays against the finest (l0 = {fine:g} m).")
    rep.table("3D resolutions: the runs against the experiment",
              ["l0 [m]", "status", "t end [s]", "fluid particles", "wall [s]"]
              + [f"{g} RMS [m]" for g in GAUGES] + ["P1 first peak t [s]", "error", "energy growth max"],
              [[f"{l0:g}", summ["status"], f"{float(cols['t'][-1]):.3f}", f"{int(cols['n_fluid'][0])}",
                f"{summ.get('wall_time_s', float('nan')):.0f}"] + [f"{res[l0]['rms'][g]:.4f}" for g in GAUGES]
               + [f"{res[l0]['p1_peak_t']:.3f}", f"{100 * res[l0]['p1_peak_error']:+.1f}%",
                  f"{100 * res[l0]['energy_growth_max']:+.2f}%"]
               for l0, _, _, cols, summ in resolutions])
    delay_table(rep, resolutions, res, "3D resolutions: event delays [s] against the finest run (with the "
                "height RMS [m] without and with the shift) and against the experiment")


def lattice_tables(rep, study, res):
    """The lattice study's two tables (``study`` coarse to fine): the runs, and the event
    delays."""
    fine = study[-1][0]
    rep.text(f"**Lattice study** (`{STUDY_2D}`: this tank, reservoir and gauges in 2D, without the "
             f"obstacle; not the experiment's flow, so the experiment's columns are for orientation "
             f"only): how late the bores run on a coarse lattice, each run against the finest "
             f"(l0 = {fine:g} m) by the same event timing.")
    rep.table("Lattice study: the runs (RMS of the heights against the finest run over the run)",
              ["l0 [m]", "status", "t end [s]", "fluid particles", "wall [s]", "energy growth max"]
              + [f"{g} RMS vs finest [m]" for g in GAUGES],
              [[f"{l0:g}", summ["status"], f"{float(cols['t'][-1]):.3f}", f"{int(cols['n_fluid'][0])}",
                f"{summ.get('wall_time_s', float('nan')):.0f}", f"{100 * max_energy_growth(cols):+.2f}%"]
               + ([f"{res[l0]['rms_fine'][g]:.4f}" for g in GAUGES] if "rms_fine" in res[l0] else ["(reference)"] * 4)
               for l0, _, _, cols, summ in study])
    delay_table(rep, study, res, "Lattice study: event delays [s] against the finest run (with the height "
                "RMS [m] without and with the shift) and against the 3D experiment")


def delay_table(rep, study, res, caption):
    """Every run's event delays (``study``: (l0, ...) coarse to fine; ``res``: lattice_delays'
    figures), against the finest run and against the experiment."""
    rows = []
    for l0, *_ in study:
        fine_lags = {(g, t0): r for g, t0, *r in res[l0].get("lags_fine", [])}
        for g, t0, t1, label, tau, r0, r1 in res[l0]["lags_exp"]:
            f = fine_lags.get((g, t0))
            rows.append([f"{l0:g}", g, f"{t0:g}-{t1:g}", label,
                         delay_text(f[2]) if f else "(reference)", f"{f[3]:.4f}" if f else "",
                         f"{f[4]:.4f}" if f else "", delay_text(tau)])
    if rows:
        rep.table(caption, ["l0 [m]", "gauge", "window [s]", "event", "delay vs finest", "RMS", "RMS shifted",
                            "delay vs experiment"], rows)


def plot_lattice(rep, study, exp):
    """The lattice study's heights (``study`` coarse to fine), every resolution on one axes per
    gauge."""
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = height_axes(plt, 4, exp, "3D experiment (with obstacle)",
                            [(f"2D, l0 = {l0:g} m", cols) for l0, _, _, cols, _ in study],
                            legend=(1, "upper left"))  # H2 stays below 0.2 m before 1.5 s: room there
    axes[-1].set_xlim(0.0, max(float(cols["t"][-1]) for _, _, _, cols, _ in study))
    axes[-1].set_xlabel("t [s]")
    rep.figure(fig, "spheric2_lattice_2d.png", "Lattice study: the 2D section's heights at each resolution")
    plt.close(fig)


def height_axes(plt, rows, exp, exp_label, runs, legend=(0, "best")):
    """A figure of ``rows`` axes sharing t, the first four the gauges H1-H4: the experiment's
    record (``exp_label``) and each (label, probes.csv columns) of ``runs``; the legend on
    axes ``legend[0]`` at matplotlib location ``legend[1]``."""
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.2 * rows), dpi=110, sharex=True)
    for ax, (g, col) in zip(axes, GAUGES.items()):
        ax.plot(exp["t_s"], exp[col], "k-", lw=0.8, label=exp_label)
        for label, cols in runs:
            ax.plot(cols["t"], cols[g], lw=1.0, label=label)
        ax.set_ylabel(f"{g} [m]")
    axes[legend[0]].legend(fontsize=7, loc=legend[1])
    return fig, axes


def plot(rep, runs, exp):
    """Heights H1-H4 and P1 of the runs ((label, probes.csv columns)) against the experiment."""
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = height_axes(plt, 5, exp, "experiment", runs)
    axes[-1].plot(exp["t_s"], exp["P1_Pa"], "k-", lw=0.5, label="experiment")
    for label, cols in runs:
        axes[-1].plot(cols["t"], cols["P1"], lw=1.0, label=label)
    axes[-1].set_ylabel("P1 [Pa]")
    axes[-1].set_xlabel("t [s]")
    rep.figure(fig, "spheric2.png", "SPHERIC test 2: water heights and P1, run vs experiment")
    plt.close(fig)


def headline(m):
    """The summary table's rows (:mod:`.summary`): the shipped 3D case's heights and P1."""
    worst = max(m["rms"][g] for g in GAUGES)
    return [("Kleefsman et al. (2005) heights H1-H4", "largest height RMS [m], shipped lattice",
             f"{worst:.3f}", "<= 0.03", worst <= 0.03 and m["status"] == "completed"),
            ("Kleefsman et al. (2005) sensor P1", "first peak time error, shipped lattice",
             f"{100 * m['p1_peak_error']:+.1f}%", "within 5%", abs(m["p1_peak_error"]) <= 0.05)]
