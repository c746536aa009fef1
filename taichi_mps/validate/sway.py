"""Forced sway sloshing: the response of a tank swayed from rest against linear modal theory.

A tank of length L with still depth h moves as X(t) = r(t) a sin(w t) (the ramp r of
:class:`~taichi_mps.solver.motion.SineMotion`, one forcing period long).  In the tank's frame
linear potential theory (Faltinsen & Timokha 2009, *Sloshing*; Ibrahim 2005, *Liquid sloshing dynamics*) writes
the surface as eta = sum_n beta_n(t) cos(k_n s), s = x - X the distance from the left wall,
k_n = n pi / L, with every odd mode driven by the tank's acceleration:

    beta_n'' + sigma_n^2 beta_n = (4 L / (n pi)^2) k_n tanh(k_n h) X''(t),
    sigma_n^2 = g k_n tanh(k_n h),

(the projection of the inertial potential -X'' x on the modes).  What the harness compares is
the water's centre of mass in the tank's frame, which linear theory gives from the same modes,

    x_c - X - L/2 = -(2 L / h) sum_{n odd} beta_n / (n pi)^2,

and which the particles give with no surface to pick: its largest excursion over the run at
each forcing period (0.8 ... 1.2 T1, T1 = 2 pi / sigma_1), the ratio to theory's, and the
period where the simulated response peaks (the parabola through the three largest) against T1.
Theory's modes are undamped and inviscid: its response at T1 grows linearly in time, and a
simulated one that falls short there says how much the method damps the wave, as the free
oscillation of ``validate sloshing`` does.  The energy check E - E0 - W (W the work the tank
did, :mod:`taichi_mps.solver.moving`) is reported over W.
"""
import math

import numpy as np

from ..scene import geometry as builder
from ..solver.motion import SineMotion
from ..solver.simulation import Simulation
from ..state import DUMMY, FLUID, WALL
from .report import Report
from .sloshing import G, LENGTH, linear_period, params_for

DEPTH = 0.1                  # m, h / L = 0.25
AMPLITUDE = 0.001            # m: the sway amplitude a (a / L = 0.25%)
PERIODS = 6.0                # the run's length in forcing periods, the first a ramp
RATIOS = (0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2)   # T / T1
QUICK_RATIOS = (0.9, 1.0, 1.1)
H_L0, QUICK_H_L0 = 20, 10
MODES = 15                   # odd modes 1, 3, ..., 2 MODES - 1 in the theory


def theory(T, t, length=LENGTH, depth=DEPTH, amplitude=AMPLITUDE, g=G):
    """x_c - X - L/2 of linear modal theory at the times ``t`` (from rest, the ramped sway of
    period ``T``): the modal equations integrated by RK4 on a step of T1 / 400."""
    motion = SineMotion(2, [amplitude, 0.0], 0.0, [0.0, 0.0], None, T, 0.0, T)
    n = np.arange(1, 2 * MODES, 2)
    k = n * math.pi / length
    sig2 = g * k * np.tanh(k * depth)
    coef = 4 * length / (n * math.pi) ** 2 * k * np.tanh(k * depth)

    def rhs(tt, y):
        b, db = y
        return np.array([db, coef * motion.acceleration(tt)[0][0] - sig2 * b])

    h = linear_period(length, depth, g) / 400
    steps = int(math.ceil(t[-1] / h))
    ts = np.linspace(0.0, steps * h, steps + 1)
    y = np.zeros((2, len(n)))
    out = [0.0]
    for i in range(steps):
        a = ts[i]
        k1 = rhs(a, y)
        k2 = rhs(a + h / 2, y + h / 2 * k1)
        k3 = rhs(a + h / 2, y + h / 2 * k2)
        k4 = rhs(a + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(float(-(2 * length / depth) * (y[0] / (n * math.pi) ** 2).sum()))
    return np.interp(t, ts, np.asarray(out))


def tank(l0, length=LENGTH, depth=DEPTH):
    xf, _ = builder.fluid_box([0.0, 0.0], [length, depth], l0)
    xw, kw = builder.tank([0.0, 0.0], [length, 2.5 * depth], l0)
    x = np.vstack([xf, xw])
    kind = np.concatenate([np.full(len(xf), FLUID), kw])
    return x, kind, len(xf)


def measure(ratio, h_l0=H_L0, numerics=None, periods=PERIODS, amplitude=AMPLITUDE):
    """One forced run at T = ratio T1: the series (t, x_c - X - L/2), its largest excursion, the
    theory's, and the energy check (``amplitude`` 0: the same tank at rest, the method's own
    still-water energy change)."""
    l0 = DEPTH / h_l0
    T1 = linear_period(LENGTH, DEPTH)
    T = ratio * T1
    x, kind, n = tank(l0)
    params = params_for(2, l0, numerics)
    ids = np.flatnonzero((kind == WALL) | (kind == DUMMY))
    motion = SineMotion(2, [amplitude, 0.0], 0.0, [LENGTH / 2, 0.0], None, T, 0.0, T)
    margin = 8 * l0 + amplitude
    sim = Simulation(x, kind, params, [-margin, -margin], [LENGTH + margin, 3 * DEPTH], loads=True,
                     moving=[(ids, motion)])
    t, d, check = [0.0], [0.0], [0.0]
    status = "completed"
    try:
        while sim.time < periods * T - 1e-12:
            info = sim.step()
            if info.health.nonfinite:
                status = f"diverged at t = {sim.time:.4g} s"
                break
            xc = float(sim.state.x.to_numpy()[:n, 0].mean())
            t.append(sim.time)
            d.append(xc - motion.pose(sim.time).d[0] - LENGTH / 2)
            check.append(info.health.energy_change)
        work = sim.work_done()
    finally:
        sim.release()
    t, d = np.asarray(t), np.asarray(d)
    d = d - d[0]   # the lattice's own centre (half a spacing off for an odd count) is the origin
    th = theory(T, t, amplitude=amplitude)
    return dict(ratio=ratio, T=T, T1=T1, h_l0=h_l0, fluid=n, status=status, series=(t, d, th),
                response=float(np.abs(d).max()), theory=float(np.abs(th).max()), work=work,
                check=float(max(check)), steps=len(t) - 1)


def peak_period(results):
    """T / T1 where the response peaks: the vertex of the parabola through the largest three."""
    rs = sorted(results, key=lambda m: m["ratio"])
    i = int(np.argmax([m["response"] for m in rs]))
    if i == 0 or i == len(rs) - 1:
        return float(rs[i]["ratio"])
    x = np.array([rs[j]["ratio"] for j in (i - 1, i, i + 1)])
    y = np.array([rs[j]["response"] for j in (i - 1, i, i + 1)])
    a, b, _ = np.polyfit(x, y, 2)
    return float(-b / (2 * a)) if a < 0 else float(rs[i]["ratio"])


def run(out_dir, quick=False, numerics=None, plots=True):
    rep = Report(out_dir, "Forced sway: the response of a swayed tank against linear modal theory")
    given = ", ".join(f"{k} = {v!r}" for k, v in (numerics or {}).items())
    h_l0 = QUICK_H_L0 if quick else H_L0
    rep.text(f"A tank L = {LENGTH} m long, still depth h = {DEPTH} m (h/L = {DEPTH / LENGTH:g}, h/l0 = {h_l0}), swayed "
             f"from rest as X = r(t) a sin(2 pi t / T), a = {AMPLITUDE * 1e3:g} mm, the ramp r one period long, "
             f"for {PERIODS:g} periods; the {'package default method' if not given else 'method with ' + given}. "
             "Response: the largest |x_c - X - L/2| of the water's centre of mass in the tank's frame; theory: "
             "the same from the undamped linear modes (15 odd modes) under the same motion. Peak: T / T1 of the "
             "parabola through the three largest responses. Energy check: the largest E - E0 - W over W "
             "(`taichi_mps/validate/sway.py`).")
    ratios = QUICK_RATIOS if quick else RATIOS
    results = [measure(r, h_l0, numerics) for r in ratios]
    rows = [[f"{m['ratio']:.2f}", f"{m['T']:.4f}", m["status"], f"{m['response'] * 1e3:.3f}",
             f"{m['theory'] * 1e3:.3f}", f"{m['response'] / m['theory']:.3f}", f"{m['work']:.3e}",
             f"{m['check'] / abs(m['work']):+.3f}" if m["work"] else "nan"] for m in results]
    rep.table("Response at each forcing period",
              ["T / T1", "T (s)", "status", "response (mm)", "theory (mm)", "ratio", "W (J/m)",
               "max (E - E0 - W) / W"], rows)
    peak = peak_period(results)
    still = measure(1.0, h_l0, numerics, amplitude=0.0)
    rep.text(f"The response peaks at T = {peak:.3f} T1 (T1 = {results[0]['T1']:.4f} s). The same tank at rest over "
             f"{PERIODS:g} T1: largest E - E0 = {still['check']:.3e} J/m, the method's own still-water energy change, "
             "which the energy check's column carries too.")
    if plots:
        _plot(rep, results)
    rep.write()
    return rep, dict(results=results, peak=peak, still=still["check"])


def _plot(rep, results):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=100, constrained_layout=True)
    rs = sorted(results, key=lambda m: m["ratio"])
    axes[0].plot([m["ratio"] for m in rs], [m["response"] * 1e3 for m in rs], "o-", label="taichi_mps")
    axes[0].plot([m["ratio"] for m in rs], [m["theory"] * 1e3 for m in rs], "k:", marker="s", label="linear theory")
    axes[0].set_xlabel("T / T1")
    axes[0].set_ylabel("max |x_c - X - L/2| (mm)")
    axes[0].legend(fontsize=8)
    m = min(rs, key=lambda r: abs(r["ratio"] - 1.0))
    t, d, th = m["series"]
    axes[1].plot(t / m["T1"], d * 1e3, lw=1, label="taichi_mps")
    axes[1].plot(t / m["T1"], th * 1e3, "k:", lw=1, label="linear theory")
    axes[1].set_xlabel("t / T1")
    axes[1].set_ylabel(f"x_c - X - L/2 (mm), T = {m['ratio']:g} T1")
    axes[1].legend(fontsize=8)
    rep.figure(fig, "sway.png", "Response curve and the record nearest resonance")
    plt.close(fig)


def headline(res):
    peak = res["peak"]
    return [("Forced sway (linear modal theory)", "T / T1 of the response's peak", f"{peak:.3f}", "1 +- 0.03",
             abs(peak - 1.0) <= 0.03)]
