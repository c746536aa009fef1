"""Hydrostatic tanks, Iribe & Nakaza §4(2) (their Figs. 6 and 7), in 3D and in 2D.

Cases (same tank, resolution and dt), each a ``numerics.method`` preset
(:mod:`taichi_mps.solver.methods`):

* ``iribe_nakaza_1`` -- pnd source (eq. 21 as printed, gamma = 1), standard pressure gradient
* ``iribe_nakaza_2`` -- divergence source with the standard gradient (eq. 22 + eq. 1)
* ``iribe_nakaza_3`` -- divergence source with the corrected gradient (eq. 22 + eq. 17),
  standard force: the paper's proposal, exactly as the paper defines it
* ``classical``      -- Koshizuka & Oka's MPS as MPS-Basic runs it
* ``default``        -- the package default

Table (over the last half of the run): mean, std, drift and min/max of the pressure at the
bottom-centre wall particle over its exact value there, rho g (H + l0/2) (the first wall layer
lies l0/2 below the floor; 2.5% above rho g H at H/l0 = 20); mean surface error in l0 (highest particle, and the median of
column tops); mean |n/n0 - 1| of fluid particles; CG iterations per step.
"""
import os

import numpy as np

from ..scene.catalog import resolve_scene
from ..scene.schema import Probe, load_scene
from .report import Report
from .runs import run_scene

CASES = ("iribe_nakaza_1", "iribe_nakaza_2", "iribe_nakaza_3", "classical", "default")


def setups(quick):
    """(label, scene name, overrides, depth) of the tanks to run."""
    if quick:
        # the domain grown for the classical method's five wall + dummy layers at l0 = 5 cm
        return [("2D", "hydrostatic_2d", ["particles.l0=0.05", "run.end_time=1.0", "domain.lo=[-0.3, -0.3]",
                                          "domain.hi=[0.8, 1.2]"], 0.5),
                ("3D", "hydrostatic_3d", ["particles.l0=1.0", "numerics.dt=0.02", "run.end_time=4.0"], 15.0)]
    return [("2D", "hydrostatic_2d", ["run.end_time=10.0"], 0.5),
            ("3D", "hydrostatic_3d", [], 15.0)]


def run_case(scene_name, overrides, out_dir, execute, reuse=False):
    """Run one case into ``out_dir``; with ``reuse``, a finished run already there with the
    same configuration (as recorded in its summary.json) is read instead of run again."""
    scene = load_scene(resolve_scene(scene_name), overrides + ["run.output_interval=0.02"])
    scene.probe += [Probe(name="density_error", kind="density_error"),
                    Probe(name="density_mean", kind="density_mean")]
    scene.render.frame_interval = 0.0
    cols, summ = run_scene(scene, out_dir, execute, reuse=reuse)
    return scene, cols, summ


def statistics(scene, cols, depth):
    t = np.array(cols["t"])
    half = t >= t[-1] / 2
    l0 = scene.particles.l0
    # the probe reads the first wall layer's particle, l0/2 below the floor
    exact = scene.physics.rho * 9.81 * (depth + 0.5 * l0)
    pb = np.array(cols["p_bottom"]) / exact
    slope = np.polyfit(t[half], pb[half], 1)[0] if half.sum() > 2 else float("nan")
    surf = (np.array(cols["surface_height"])[half] - depth) / l0
    med = (np.array(cols["surface_median"])[half] - depth) / l0
    dens = np.array(cols["density_error"])[half]
    dmean = np.array(cols["density_mean"])
    return {
        "mean": pb[half].mean(), "std": pb[half].std(), "drift_per_s": slope,
        "min": pb[half].min(), "max": pb[half].max(),
        "surface_err_l0": surf.mean(), "median_err_l0": med.mean(),
        "density_err": np.nanmean(dens), "compression_change": dmean[-1] - dmean[1] if len(dmean) > 1 else 0.0,
        "cg_it": np.mean(cols["cg_iterations"][1:]),
        "t": t, "pb": pb, "surface": np.array(cols["surface_height"]), "median": np.array(cols["surface_median"]),
    }


def run(out_dir, execute, quick=False, plots=True, only=None, reuse=False):
    """``execute(scene, run_dir) -> summary`` runs one case (see :mod:`taichi_mps.validate`)."""
    rep = Report(out_dir, "Hydrostatic tanks (Iribe & Nakaza §4(2), Figs. 6-7)")
    rep.text("Cases: the numerics.method presets " + ", ".join(f"`{c}`" for c in CASES)
             + " (taichi_mps/solver/methods.py).")
    results = {}
    for label, name, over, depth in setups(quick):
        if only and label not in only:
            continue
        rows = []
        for case in CASES:
            d = os.path.join(out_dir, f"{label}_{case}")
            scene, cols, summ = run_case(name, over + [f"numerics.method={case}"], d, execute, reuse=reuse)
            st = statistics(scene, cols, depth)
            st["status"] = summ["status"]
            results[(label, case)] = st
            rows.append([case, summ["status"], f"{st['mean']:.4f}", f"{st['std']:.4f}", f"{st['drift_per_s']:+.2e}",
                         f"{st['min']:.3f}/{st['max']:.3f}", f"{st['surface_err_l0']:+.2f}",
                         f"{st['median_err_l0']:+.2f}", f"{st['density_err']:.4f}",
                         f"{100 * st['compression_change']:+.2f}%", f"{st['cg_it']:.1f}"])
        sc = load_scene(resolve_scene(name), over)
        rep.table(f"{label} tank: l0 = {sc.particles.l0} m, dt = {sc.numerics.dt} s, {sc.run.end_time} s "
                  f"simulated, depth {depth} m (statistics over the last half)",
                  ["case", "status", "p / rho g (H + l0/2) mean", "std", "drift /s", "min/max", "surface (highest) - H [l0]",
                   "surface (median) - H [l0]", "mean abs(n/n0 - 1)", "compression change", "CG it/step"], rows)
        if plots:
            _plot(rep, label, depth, {c: results[(label, c)] for c in CASES})
    rep.write()
    return rep, results


def _plot(rep, label, depth, res):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4), dpi=100)
    for case, st in res.items():
        a.plot(st["t"][1:], st["pb"][1:], lw=1, label=case)
        b.plot(st["t"], st["surface"], lw=1, label=f"{case} (highest)")
    a.axhline(1.0, color="k", ls="--", lw=1)
    b.axhline(depth, color="k", ls="--", lw=1)
    a.set_xlabel("t [s]"); a.set_ylabel("p / rho g (H + l0/2) (bottom centre)"); a.legend(fontsize=8)
    b.set_xlabel("t [s]"); b.set_ylabel("highest fluid particle [m]"); b.legend(fontsize=8)
    a.set_ylim(0, 2)
    fig.tight_layout()
    rep.figure(fig, f"hydrostatic_{label}.png", f"{label}: bottom pressure and surface height")
    plt.close(fig)


def headline(results):
    """The summary table's rows (:mod:`.summary`): the default's bottom pressure, mean and std
    over the run's second half, per tank."""
    out = []
    for (label, case), st in results.items():
        if case != "default":
            continue
        std_max = 0.02 if label == "2D" else 0.01
        out.append((f"rho g (H + l0/2), {label} tank", "first wall layer's pressure mean / std [exact]",
                    f"{st['mean']:.4f} / {st['std']:.4f}", f"1 +- 0.01 / <= {std_max:g}",
                    abs(st["mean"] - 1) <= 0.01 and st["std"] <= std_max and st["status"] == "completed"))
    return out
