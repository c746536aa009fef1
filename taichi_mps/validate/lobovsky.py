"""Lobovsky et al. (2014) dam break, H = 0.3 m (2D), against the measured data.

Water levels at gauges H1..H4 (x = 0.300, 0.865, 1.114, 1.3625 m; the experiment's series
1_2, 2_3, 3_3, 4_4 as compared by TNL-SPH) as h/H against T = t sqrt(g/H), and the pressure
of sensor 1 (z = 3 mm on the downstream wall; the data are one realisation, 'peak event 5').
Metrics: RMS of h/H over T <= 5 (before the wave reflected at the downstream wall returns),
the impact time at sensor 1 (first T with p > 0.5 rho g H) and its peak p/rho g H.
"""
import gzip
import os

import numpy as np

from ..scene.catalog import resolve_scene
from ..scene.schema import load_scene
from . import realisations as real
from .report import Report
from .sensors import HEADERS as SENSOR_HEADERS
from .sensors import first_impact
from .sensors import rows as sensor_table
from .runs import run_scene

H = 0.3
G = 9.81
GAUGES = {"H1": "1_2", "H2": "2_3", "H3": "3_3", "H4": "4_4"}
# the methods compared: numerics.method presets (taichi_mps/solver/methods.py)
CASES = ("default", "classical")
T_RMS = 5.0
IMPACT = 0.5
# A run whose adaptive dt falls below 2% of numerics.dt (10 us at l0 = 10 mm) has blown up
# (velocities ~100 m/s in a 2.4 m/s flow): stop it there rather than crawl on.
MIN_DT_RATIO = 0.02


DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
LEVELS = "lobovsky2014_H300_water_levels.csv"
PRESSURE = "lobovsky2014_H300_pressure_event5.csv"
# probe name -> column of the pressure file (sensors 1-4, z = 3, 15, 30, 80 mm)
SENSORS = {"P1": "p_sensor1", "P2": "p_sensor2", "P3": "p_sensor3", "P4": "p_sensor4"}
PRESSURE_VENDORED = "lobovsky2014_H300_pressure_event5_sensors.csv.gz"

# configuration keys a reused run may differ in (runs.finished): health too, as this harness
# sets its own dt-collapse limit
REUSE_IGNORE = ("source_path", "health")


def validation_dir():
    """The folder of the full reference CSVs: $TAICHI_MPS_VALIDATION_DATA, or a shared/validation
    beside the checkout; None when neither holds them (the vendored copies are used then)."""
    here = os.path.dirname(os.path.abspath(__file__))
    for base in (os.environ.get("TAICHI_MPS_VALIDATION_DATA"),
                 os.path.join(here, "..", "..", "..", "shared", "validation"),
                 os.path.join(here, "..", "..", "shared", "validation"),
                 os.path.join(os.getcwd(), "..", "shared", "validation")):
        if base and os.path.isfile(os.path.join(base, LEVELS)):
            return base
    return None


def reference_files():
    """(water levels CSV, pressure CSV): the full files where found, else the copies shipped
    in ``taichi_mps/validate/data`` (water levels whole; sensors 1-4 of the pressure file)."""
    base = validation_dir()
    if base is not None and os.path.isfile(os.path.join(base, PRESSURE)):
        return os.path.join(base, LEVELS), os.path.join(base, PRESSURE)
    return os.path.join(DATA, LEVELS), os.path.join(DATA, PRESSURE_VENDORED)


def read_csv(path):
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt") as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    head = lines[0].strip().split(",")
    data = np.array([[float(v) for v in ln.strip().split(",")] for ln in lines[1:] if ln.strip()])
    return {h: data[:, k] for k, h in enumerate(head)}


def metrics(cols, levels, exp_imp):
    """RMS of h/H per gauge over T <= T_RMS (or the run's end), sensor-1 impact time (first
    T with p > IMPACT rho g H), its relative error against the measured one, and the peak."""
    T = np.array(cols["t"]) * np.sqrt(G / H)
    rms = {}
    for g, series in GAUGES.items():
        sel = levels["T"] <= min(T_RMS, T[-1])
        sim = np.interp(levels["T"][sel], T, np.array(cols[g]) / H)
        rms[g] = float(np.sqrt(((sim - levels[series][sel]) ** 2).mean()))
    p1 = np.array(cols["P1"]) / (1000.0 * G * H)
    hit = np.flatnonzero(p1 > IMPACT)
    imp = float(T[hit[0]]) if hit.size else float("nan")
    return {"T": T, "cols": cols, "rms": rms, "impact": imp, "impact_error": (imp - exp_imp) / exp_imp,
            "peak": float(p1.max())}


def planned_runs(out_dir, quick=False, cases=None, realisations=0, sets=()):
    """(l0, case label, scene, run folder) of every run of the report, in its order (also what
    ``validate --jobs`` runs in parallel before the report reads them back); ``realisations``:
    that many runs of the default per l0 besides, seeds 1.. moved by :mod:`.realisations`
    (case label "realisation K"); ``sets``: further scene overrides of every run."""
    # the tank (1.61 m) admits l0 = 10 mm and its halves only.  T <= 5 (t = 0.87 s) holds the
    # gauge metrics and the impact; 1.2 s shows what follows
    resolutions = [0.01] if quick else [0.01, 0.005]
    end = 0.9 if quick else 1.2
    # (case label, run folder's tag, the case's overrides)
    todo = [(case, case, [f"numerics.method={case}"]) for case in CASES if cases is None or case in cases]
    todo += [(f"{real.LABEL} {k}", f"{real.LABEL}{k}", real.overrides(k)) for k in range(1, realisations + 1)]
    out = []
    for l0 in resolutions:
        base = [f"particles.l0={l0}", f"run.end_time={end}", f"health.min_dt_ratio={MIN_DT_RATIO}"]
        for case, tag, overrides in todo:
            scene = load_scene(resolve_scene("lobovsky_2014"), base + overrides + list(sets))
            scene.render.frame_interval = 0.0
            out.append((l0, case, scene, os.path.join(out_dir, f"l0_{l0:g}_{tag}")))
    return out


def realisation_rows(results):
    """One row per l0 over the runs labelled "realisation K" in ``results`` {(l0, case): metrics}:
    the impact error of each, their mean, range and how many lie within 3%, and the largest
    gauge RMS of each gauge over them."""
    rows = []
    for l0, group in real.by_l0([(l0, m) for (l0, case), m in results.items() if real.is_realisation(case)]):
        ms = [m for _, m in group]
        rows.append([f"{l0:g}", str(len(ms))] + real.spread_cells([m["impact_error"] for m in ms], 0.03)
                    + [" / ".join(f"{max(m['rms'][g] for m in ms):.3f}" for g in GAUGES),
                       ", ".join(sorted({m["status"] for m in ms}))])
    return rows


def run(out_dir, execute, quick=False, plots=True, cases=None, reuse=False, realisations=0, sets=()):
    """``execute(scene, run_dir) -> summary`` runs one case (see :mod:`taichi_mps.validate`);
    ``cases``: the presets of :data:`CASES` to run, default all; ``reuse``:
    read finished runs with the same configuration instead of rerunning them; ``realisations``:
    as :func:`planned_runs`, tabled by :func:`realisation_rows`."""
    rep = Report(out_dir, "Lobovsky et al. (2014) dam break, H = 0.3 m")
    levels_file, press_file = reference_files()
    levels = read_csv(levels_file)
    press = read_csv(press_file)
    rep.text(f"Reference data: `{levels_file}`, `{press_file}`.")
    exp_imp = float(press["T"][np.argmax(press["p_sensor1"] > IMPACT)])
    exp_peak = float(press["p_sensor1"][press["T"] < 7].max())
    rows, results, sensor_rows = [], {}, []
    exp_sensors = {n: first_impact(press["T"], press[col], IMPACT, 0.1, 0.5) for n, col in SENSORS.items()}
    if sets:
        rep.text("Every run with the further settings " + ", ".join(f"`{x}`" for x in sets) + ".")
    for l0, case, scene, d in planned_runs(out_dir, quick, cases, realisations, sets):
        cols, summ = run_scene(scene, d, execute, reuse=reuse, ignore=REUSE_IGNORE)
        m = metrics(cols, levels, exp_imp)
        m["status"] = summ["status"]
        m["end"] = float(cols["t"][-1])
        if real.is_realisation(case):
            results[(l0, case)] = m
            continue
        rows.append([f"{l0:g}", case, summ["status"], f"{m['end']:.3f}"]
                    + [f"{m['rms'][g]:.3f}" for g in GAUGES]
                    + [f"{m['impact']:.3f}", f"{100 * m['impact_error']:+.1f}%", f"{m['peak']:.2f}"])
        results[(l0, case)] = m
        if case.split(" (")[0] == "default":
            sim = {n: first_impact(m["T"], np.array(cols[n]) / (1000.0 * G * H), IMPACT, 0.1, 0.5)
                   for n in SENSORS}
            sensor_rows += [[f"{l0:g}"] + r for r in sensor_table(list(SENSORS), sim, exp_sensors, "{:.3f}")]
    rep.text(f"Measured sensor-1 impact (first T with p > {IMPACT} rho g H): T = {exp_imp:.3f}; "
             f"peak p/rho g H = {exp_peak:.2f} (one realisation: peaks scatter strongly between runs).")
    rep.table(f"RMS of h/H over T <= {T_RMS} per gauge; sensor-1 impact time and peak",
              ["l0", "case", "status", "t end [s]", "H1 RMS", "H2 RMS", "H3 RMS", "H4 RMS", "impact T", "impact error",
               "peak p/rho g H"], rows)
    rep.table(f"Pressure sensors P1-P4 (5 mm round sensors, area-averaged; the default method) against "
              f"the measured event 5, T = t sqrt(g/H), p/rho g H: impact = first T with p > {IMPACT}; peak over "
              f"the 0.5 after it; impulse = int p dT over [impact - 0.1, impact + 0.5]. One realisation: "
              f"Lobovsky et al. report peaks scattering strongly between repeats (their statistics are not "
              f"in the data at hand); probes.csv samples every output interval.",
              ["l0"] + SENSOR_HEADERS, sensor_rows)
    if realisations:
        rep.table(f"Sensor-1 impact over realisations of the default: every fluid particle moved by up to "
                  f"{real.JITTER:g} l0 (particles.jitter), seeds 1-{realisations}; the impact is a chaotic event (which "
                  f"single-sample spike first crosses {IMPACT} rho g H), the gauges are not",
                  ["l0", "runs", "impact error, each", "mean", "range", "within 3%",
                   "largest RMS H1 / H2 / H3 / H4", "status"], realisation_rows(results))
    if plots:
        _plot(rep, {k: v for k, v in results.items() if not real.is_realisation(k[1])}, levels, press)
    rep.write()
    return rep, results


def _plot(rep, results, levels, press):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 5, figsize=(20, 3.6), dpi=90)
    for ax, (g, series) in zip(axes, GAUGES.items()):
        ax.plot(levels["T"], levels[series], "k.", ms=2, label="experiment")
        for (l0, case), r in results.items():
            ax.plot(r["T"], np.array(r["cols"][g]) / H, lw=1, label=f"{case.split(' (')[0]}, l0={l0:g}")
        ax.set_title(g)
        ax.set_xlabel("t sqrt(g/H)")
        ax.set_ylabel("h/H")
    axes[0].legend(fontsize=7)
    ax = axes[-1]
    ax.plot(press["T"], press["p_sensor1"], "k-", lw=0.5, label="experiment (event 5)")
    for (l0, case), r in results.items():
        ax.plot(r["T"], np.array(r["cols"]["P1"]) / (1000 * G * H), lw=1, label=f"{case.split(' (')[0]}, l0={l0:g}")
    ax.set_xlim(0, 8)
    ax.set_title("sensor 1, z = 3 mm")
    ax.set_xlabel("t sqrt(g/H)")
    ax.set_ylabel("p / rho g H")
    fig.tight_layout()
    rep.figure(fig, "lobovsky.png", "Water levels and sensor-1 pressure")
    plt.close(fig)


def headline(results):
    """The summary table's rows (:mod:`.summary`): the default's gauges and sensor-1 impact per
    lattice, and the impact over realisations where they were run."""
    out = []
    for (l0, case), m in sorted(results.items(), key=lambda kv: -kv[0][0]):
        if case != "default":
            continue
        worst = max(m["rms"][g] for g in GAUGES)
        out.append(("Lobovsky et al. (2014) gauges H1-H4", f"l0 = {l0 * 1000:g} mm: largest level RMS (h/H)",
                    f"{worst:.3f}", "<= 0.03", worst <= 0.03 and m["status"] == "completed"))
        out.append(("Lobovsky et al. (2014) sensor 1", f"l0 = {l0 * 1000:g} mm: first-impact time error",
                    f"{100 * m['impact_error']:+.1f}%", "within 3%", abs(m["impact_error"]) <= 0.03))
    for l0, group in real.by_l0([(l0, m) for (l0, case), m in results.items() if real.is_realisation(case)]):
        errs = [m["impact_error"] for _, m in group]
        mean = sum(errs) / len(errs)
        out.append(("Lobovsky et al. (2014) sensor 1", f"l0 = {l0 * 1000:g} mm: impact error, mean of "
                    f"{len(errs)} realisations", f"{100 * mean:+.1f}%", "within 3%", abs(mean) <= 0.03))
    return out
