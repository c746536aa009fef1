"""The 2D dam break of Koshizuka & Oka (1996): surge front against the experiments, residual
column height and the energy budget, on the shipped ``dam_break_2d`` (the package default method).

Reference: the surge front of a column of aspect ratio n^2 = H/L = 2 (the scene's 0.146 x
0.292 m), Z = z/L against T = t sqrt(2 g/L): Martin & Moyce (1952, Fig. 3; columns a = 2.25 in
and 1.125 in) and the measurement Koshizuka & Oka (1996) compare with (see the data file's
header).  Metrics:

* front: RMS and largest error of Z(T) at the experiment's points, for the leading fluid
  particle and for the leading particle of the largest connected body (:mod:`..scene.bodies`),
  over the points before the surge reaches the far wall (Z < 0.95 Z_wall, Z_wall = 4);
* column height H(t)/H0 at the back wall (contiguous water level), tabulated against
  T' = t sqrt(g/L) -- no measured series is at hand for it, so it is reported, not scored;
* energy: the largest E(t) - E(0) in % of the releasable energy, the largest speed ratio
  and the fluid lost (the run's own budget, :mod:`..scene.energy`).
"""
import os

import numpy as np

from ..scene.catalog import resolve_scene
from ..scene.schema import load_scene
from .lobovsky import read_csv
from .report import Report
from .runs import max_energy_growth, run_scene

G = 9.81
FILE = "dambreak_front_martin_moyce_1952.csv"
DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
SERIES = {0: "Martin & Moyce a = 2.25 in", 1: "Martin & Moyce a = 1.125 in", 2: "Koshizuka & Oka 1996"}
WALL_FRACTION = 0.95
HEIGHT_T = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)  # T' = t sqrt(g/L) at which the column height is listed


def reference():
    """{series label: (T, Z)} of the measured surge front."""
    d = read_csv(os.path.join(DATA, FILE))
    return {SERIES[int(k)]: (d["T"][d["series"] == k], d["Z"][d["series"] == k]) for k in sorted(set(d["series"]))}


def front_errors(t, z, ref, L, z_wall):
    """RMS and largest |Z_sim - Z_exp| over the experiment's points with Z_exp < 0.95 z_wall
    and T within the run; (rms, max, number of points)."""
    T = np.asarray(t, float) * np.sqrt(2.0 * G / L)
    Z = np.asarray(z, float) / L
    Te, Ze = ref
    sel = (Ze < WALL_FRACTION * z_wall) & (Te <= T[-1])
    if not sel.any():
        return float("nan"), float("nan"), 0
    err = np.interp(Te[sel], T, Z) - Ze[sel]
    return float(np.sqrt((err ** 2).mean())), float(np.abs(err).max()), int(sel.sum())


def geometry(scene):
    """(L, H0, Z_wall) of the scene: the first fluid block's width and height, the tank's
    inner width over L."""
    f = scene.fluid[0]
    L = f.hi[0] - f.lo[0]
    H0 = f.hi[-1] - f.lo[-1]
    tank = next(w for w in scene.wall if w.type == "tank")
    return L, H0, (tank.hi[0] - tank.lo[0]) / L


def metrics(cols, scene):
    L, H0, z_wall = geometry(scene)
    t = np.asarray(cols["t"], float)
    out = {"front": {}, "L": L, "H0": H0, "z_wall": z_wall}
    for label, ref in reference().items():
        out["front"][label] = {probe: front_errors(t, cols[probe], ref, L, z_wall) for probe in ("front", "front_body")}
    Tp = t * np.sqrt(G / L)
    h = np.asarray(cols["column_height"], float) / H0
    out["height"] = {T: float(np.interp(T, Tp, h)) if T <= Tp[-1] else float("nan") for T in HEIGHT_T}
    out["energy_growth_max"] = max_energy_growth(cols)
    out["speed_ratio_max"] = float(np.nanmax(np.asarray(cols["speed_ratio"], float)))
    n = np.asarray(cols["n_fluid"], float)
    out["lost"] = int(n[0] - n[-1])
    out["lost_fraction"] = float((n[0] - n[-1]) / n[0])
    return out


def run(out_dir, execute, quick=False, plots=True, reuse=False, sets=()):
    """``execute(scene, run_dir) -> summary`` runs the case (see :mod:`taichi_mps.validate`);
    ``sets``: further scene overrides."""
    rep = Report(out_dir, "2D dam break (Koshizuka & Oka 1996): surge front, column height, energy")
    end = 0.5 if quick else 3.0
    over = [f"run.end_time={end}"] + (["particles.l0=0.0146"] if quick else [])
    scene = load_scene(resolve_scene("dam_break_2d"), over + list(sets))
    scene.render.frame_interval = 0.0
    cols, summ = run_scene(scene, os.path.join(out_dir, "run"), execute, reuse=reuse)
    m = metrics(cols, scene)
    m["status"] = summ["status"]
    rep.text(f"Shipped scene `dam_break_2d` (l0 = {scene.particles.l0:g} m, {summ['particles']['fluid']} fluid "
             f"particles), the package default method{' with ' + ', '.join(sets) if sets else ''}, to t = "
             f"{end:g} s. Front data: `{FILE}` "
             f"(header: sources). Points with Z < {WALL_FRACTION} x {m['z_wall']:g} (before the far wall).")
    rows = []
    for label, per in m["front"].items():
        for probe, (rms, mx, n) in per.items():
            rows.append([label, "leading particle" if probe == "front" else "connected body",
                         f"{rms:.3f}", f"{mx:.3f}", str(n)])
    rep.table("Surge front Z = z/L against T = t sqrt(2g/L)", ["reference", "front", "RMS error (Z)", "max error (Z)",
                                                               "points"], rows)
    rep.table("Residual column height H/H0 at the back wall (no measured series scored)",
              ["T' = t sqrt(g/L)"] + [f"{T:g}" for T in HEIGHT_T],
              [["H/H0"] + [f"{m['height'][T]:.3f}" for T in HEIGHT_T]])
    rep.table("Energy budget and particle quality",
              ["status", "t end [s]", "energy growth max", "speed ratio max", "fluid lost"],
              [[summ["status"], f"{float(cols['t'][-1]):.3f}", f"{100 * m['energy_growth_max']:+.2f}%",
                f"{m['speed_ratio_max']:.2f}", f"{m['lost']} ({100 * m['lost_fraction']:.2f}%)"]])
    if plots:
        _plots(rep, cols, m)
    rep.write()
    return rep, m


def _plots(rep, cols, m):
    plt = rep.pyplot()
    if plt is None:
        return
    L, H0 = m["L"], m["H0"]
    t = np.asarray(cols["t"], float)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), dpi=110)
    for (label, (Te, Ze)), mk in zip(reference().items(), "osd"):
        axes[0].plot(Te, Ze, mk, mfc="none", color="k", label=label)
    T = t * np.sqrt(2 * G / L)
    axes[0].plot(T, np.asarray(cols["front"]) / L, lw=1.0, label="leading particle")
    axes[0].plot(T, np.asarray(cols["front_body"]) / L, lw=1.4, label="connected body")
    axes[0].set_xlim(0, 4)
    axes[0].set_ylim(1, m["z_wall"] + 0.2)
    axes[0].set_xlabel("T = t sqrt(2g/L)")
    axes[0].set_ylabel("Z = z/L")
    axes[0].legend(fontsize=7)
    axes[1].plot(t * np.sqrt(G / L), np.asarray(cols["column_height"]) / H0)
    axes[1].set_xlabel("T' = t sqrt(g/L)")
    axes[1].set_ylabel("H/H0 at the back wall")
    axes[2].plot(t, 100 * np.asarray(cols["energy_growth"], float))
    axes[2].axhline(0.0, color="k", lw=0.5)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("E - E0 [% of releasable]")
    fig.tight_layout()
    rep.figure(fig, "dambreak.png", "Surge front against the experiments, column height, energy")
    plt.close(fig)


def headline(m):
    """The summary table's rows (:mod:`.summary`): the surge front against each reference, and
    the energy budget."""
    out = [(label, "surge front RMS error (Z), leading particle", f"{per['front'][0]:.3f}", "", None)
           for label, per in m["front"].items()]
    out.append(("a gravity-driven flow loses energy", "largest E - E0, of the releasable energy",
                f"{100 * m['energy_growth_max']:+.2f}%", "<= +1%", m["energy_growth_max"] <= 0.01))
    return out
