"""Free sloshing: the first standing mode of a closed tank against linear theory, and where its
energy goes.

A tank of length L holds water of still depth h; the surface is released at rest at
eta(x, 0) = a cos(k x), k = pi / L.  Linear potential theory (gravity waves on depth h; the
walls select k = pi/L) gives the first natural period

    T1 = 2 pi / sqrt(g k tanh(k h))

(e.g. Ibrahim 2005, *Liquid sloshing dynamics*; Faltinsen & Timokha 2009), and an inviscid
wave keeps its amplitude.  With nu = 1e-6 m^2/s the boundary layers at the walls are
sqrt(nu T1) ~ 0.9 mm thick, 0.4% of h = 0.2 m, and the decay they cause is of that order per
period (Keulegan 1959, J. Res. NBS 63C): far below the 10% the amplitude target allows.  The mode moves water from one side to the other, so the fluid's centre
of mass x_c(t) swings about L/2 with the mode's period and an amplitude proportional to a.

What is measured (:func:`measure`), on a cell-centred lattice with the particles below the
initial surface, tank walls and dummy layers as a scene builds them, with the package default
method (or the settings given) and the adaptive time step:

* the period: twice the mean interval between the crossings of x_c = L/2 (interpolated
  between steps), against T1;
* the amplitude: |x_c - L/2| at the turning point nearest t = 3 T1 against its value at t = 0
  (the extreme between the crossings about 3 T1);
* the wave's energy: E_wave(t) = E_released + (E(t) - E(0)), with E_released = M g (z_c(0) -
  z_flat) the potential energy the lattice releases settling flat (z_flat: the mean height of
  the N lowest lattice sites of the tank), as a fraction of E_released at 3 T1; the growth
  max (E - E(0)) / E_released over the run is the health check's criterion;
* the energy change per term of the step (:mod:`taichi_mps.solver.energy_terms`) at 3 T1,
  as a fraction of E_released: which term takes the wave's energy, and which adds to it (the
  explicit step and the pressure correction as one, the projection: see REPORTED).

The amplitude ratio and the energy ratio measure the same decay two ways (for a linear mode
the energy goes as the square of the amplitude): the first from the fluid's motion, the
second from its energy, which also holds any energy the particles' arrangement takes or gives
(a column that expands raises E without the wave growing).
"""
import math

import numpy as np

from ..scene import geometry as builder
from ..scene.schema import scene_from_dict
from ..solver.energy_terms import EnergyTerms
from ..solver.params import SolverParams
from ..solver.simulation import Simulation
from ..state import FLUID
from .report import Report

G, RHO = 9.81, 1000.0
LENGTH = 0.4                 # m
AMPLITUDE = 0.05             # a / h
PERIODS = 3.0                # the amplitude and the energy are read at this many periods
DT_MAX = 2e-3                # s: the adaptive step's maximum
# (h / L, h / l0): two depth ratios, two spacings; quick: the first
CASES = ((0.5, 40), (0.5, 20), (0.25, 40), (0.25, 20))
WIDTH_LAYERS = 4             # 3D: a slab this many l0 wide between side walls
# the terms the report tables: the explicit step and the pressure correction as one, the
# "projection" (each alone holds gravity's time-integration error, -1/2 m g^2 dt^2 a step,
# and its cancellation, ~100 times the wave's energy), then the dissipative terms
REPORTED = ("projection", "collision", "fluid_collision", "shifting")
BLOWN_UP = 10.0              # |u| / sqrt(2 g h) taken as divergence (the health check warns at 2.5)


def linear_period(length, depth, g=G):
    k = math.pi / length
    return 2.0 * math.pi / math.sqrt(g * k * math.tanh(k * depth))


def tank_case(dim, length, depth, l0, amplitude):
    """(x, kind, lo, hi, fluid mask, released energy per unit mass g): the particles below
    eta = a cos(pi x / L) in a tank of length L, walls 2 h high (3D: a slab between side walls)."""
    a = amplitude * depth
    k = math.pi / length
    width = [WIDTH_LAYERS * l0] * (dim - 2)
    xf, _ = builder.fluid_box([0.0] * dim, [length] + width + [depth + a], l0)
    xf = xf[xf[:, -1] < depth + a * np.cos(k * xf[:, 0])]
    xw, kw = builder.tank([0.0] * dim, [length] + width + [2.0 * depth], l0)
    x = np.vstack([xf, xw])
    kind = np.concatenate([np.full(len(xf), FLUID), kw])
    # the flat state of the same particles: the len(xf) lowest sites of the tank's lattice
    sites = builder.fluid_box([0.0] * dim, [length] + width + [2.0 * depth], l0)[0]
    z_flat = np.sort(sites[:, -1])[: len(xf)].mean()
    lo = [-6 * l0] * dim
    hi = [length + 6 * l0] + [w + 6 * l0 for w in width] + [2.5 * depth]
    return x, kind, lo, hi, len(xf), float(xf[:, -1].mean() - z_flat)


def params_for(dim, l0, numerics=None):
    """Solver parameters of a ``[numerics]`` table (scene keys, ``method`` among them), checked
    as a scene's are (:class:`~taichi_mps.errors.SceneError` naming the key); dt defaults to
    DT_MAX."""
    table = {"dt": DT_MAX, **(numerics or {})}
    scene = scene_from_dict({"name": "sloshing", "particles": {"dim": dim, "l0": l0},
                             "domain": {"lo": [0.0] * dim, "hi": [1.0] * dim},
                             "fluid": [{"lo": [0.0] * dim, "hi": [0.5] * dim}],
                             "physics": {"rho": RHO, "gravity": [0.0] * (dim - 1) + [-G]},
                             "numerics": table}, path="validate sloshing --set")
    return SolverParams.from_sections(dim, l0, scene.physics, scene.numerics)


def measure(depth_ratio=0.5, h_l0=40, dim=2, numerics=None, periods=PERIODS, length=LENGTH,
            amplitude=AMPLITUDE, terms=True):
    """One free oscillation (module docstring): a dict of the period ratio, the amplitude and
    energy ratios at ``periods`` T1, the largest energy growth and its time, the energy per
    term, the largest speed and the series (t, x_c - L/2, E - E0) for plots.  ``numerics``:
    a ``[numerics]`` table (:func:`params_for`; none: the package default)."""
    depth = depth_ratio * length
    l0 = depth / h_l0
    T = linear_period(length, depth)
    x, kind, lo, hi, n, dz = tank_case(dim, length, depth, l0, amplitude)
    params = params_for(dim, l0, numerics)
    mass = RHO * l0 ** dim
    released = n * mass * G * dz
    if dz < 1e-3 * l0:
        raise ValueError(f"a = {amplitude:g} h = {amplitude * depth:g} m is below the lattice's resolution "
                         f"(l0 = {l0:g} m): the initial surface is flat")
    sim = Simulation(x, kind, params, lo, hi)
    budget = EnergyTerms(sim) if terms else None
    t, d, de = [0.0], [x[:n, 0].mean() - length / 2], [0.0]
    vmax = [0.0]
    status = "completed"
    # the turning point at `periods` T1 lies within a quarter period after it
    until = (periods + 0.4) * T
    try:
        while sim.time < until - 1e-12:
            info = sim.step()
            h = info.health
            if h.nonfinite or h.vmax > BLOWN_UP * math.sqrt(2 * G * depth):
                status = f"diverged at t = {sim.time:.4g} s"
                break
            xs = sim.state.x.to_numpy()[:n]
            t.append(sim.time)
            d.append(float(xs[:, 0].mean()) - length / 2)
            de.append(h.energy_change)
            vmax.append(h.vmax)
    finally:
        sim.release()
    ts, cum = budget.series() if budget else ([], {})
    t, d, de = np.asarray(t), np.asarray(d), np.asarray(de)
    out = dict(dim=dim, depth_ratio=depth_ratio, h_l0=h_l0, l0=l0, fluid=n, T1=T, released=released,
               status=status, series=(t, d, de), steps=len(t) - 1,
               speed=float(max(vmax)) / math.sqrt(2 * G * depth))
    k = np.flatnonzero(d[:-1] * d[1:] < 0)
    crossings = t[k] - d[k] * (t[k + 1] - t[k]) / (d[k + 1] - d[k])
    out["period"] = (2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1) / T
                     if len(crossings) >= 3 else float("nan"))
    # the extreme between the crossings about `periods` T1
    near = [c for c in crossings if abs(c - (periods - 0.25) * T) < 0.2 * T]
    after = [c for c in crossings if abs(c - (periods + 0.25) * T) < 0.2 * T]
    if near and after:
        sel = (t > near[0]) & (t < after[0])
        out["amplitude"] = float(np.abs(d[sel]).max() / abs(d[0]))
    else:
        out["amplitude"] = float("nan")
    at = np.searchsorted(t, periods * T)
    out["energy"] = 1.0 + float(de[at]) / released if at < len(t) else float("nan")
    g = de / released
    out["growth"] = float(g.max())
    out["growth_time"] = float(t[int(g.argmax())])
    out["terms"] = {}
    if len(ts):
        j = min(np.searchsorted(ts, periods * T), len(ts) - 1)
        out["terms"] = {name: float(c[j]) / released for name, c in cum.items()}
    if "pressure" in out["terms"]:
        out["terms"]["projection"] = out["terms"]["gravity_viscosity"] + out["terms"]["pressure"]
    return out


def run(out_dir, quick=False, numerics=None, plots=True):
    rep = Report(out_dir, "Free sloshing: the first standing mode against linear theory")
    given = ", ".join(f"{k} = {v!r}" for k, v in (numerics or {}).items())
    rep.text(f"A tank L = {LENGTH} m long, still depth h; the surface released at rest at a cos(pi x / L), "
             f"a = {AMPLITUDE:g} h; the {'package default method' if not given else 'method with ' + given} "
             f"with the adaptive time step (dt <= {DT_MAX:g} s). Period: twice the mean interval between the "
             "crossings of the centre of mass x_c = L/2, against T1 = 2 pi / sqrt(g k tanh kh). Amplitude: "
             f"|x_c - L/2| at the turning point nearest {PERIODS:g} T1 over its initial value (ideal: 1). Wave "
             f"energy at {PERIODS:g} T1 over the releasable energy (ideal: 1); growth: the largest E - E0 over "
             "the releasable energy (the health check warns above 1%). Energy per term: the change of E over "
             "each term of the step, summed to 3 T1, in releasable energies (`taichi_mps/validate/sloshing.py`).")
    cases = CASES[:1] if quick else CASES
    results = [measure(r, n, numerics=numerics) for r, n in cases]
    names = [k for k in REPORTED if any(k in m["terms"] for m in results)]
    rows = []
    for m in results:
        rows.append([f"{m['depth_ratio']:g}", str(m["h_l0"]), str(m["fluid"]), m["status"], f"{m['period']:.4f}",
                     f"{m['amplitude']:.3f}", f"{m['energy']:.3f}", f"{100 * m['growth']:+.1f}% at {m['growth_time']:.2f} s",
                     f"{m['speed']:.3f}"] + [f"{m['terms'].get(k, 0.0):+.3f}" for k in names])
    rep.table("Free oscillation of the first mode",
              ["h / L", "h / l0", "fluid", "status", "T / T1", f"amplitude at {PERIODS:g} T1",
               f"wave energy at {PERIODS:g} T1", "max growth", "max |u| / sqrt(2 g h)"]
              + [f"dE {k}" for k in names], rows)
    if plots:
        _plot(rep, results)
    rep.write()
    return rep, results


def _plot(rep, results):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=100, constrained_layout=True)
    for m in results:
        t, d, de = m["series"]
        label = f"h/L = {m['depth_ratio']:g}, h/l0 = {m['h_l0']}"
        axes[0].plot(t / m["T1"], d / abs(d[0]), lw=1, label=label)
        axes[1].plot(t / m["T1"], 1 + de / m["released"], lw=1, label=label)
    tt = np.linspace(0, PERIODS + 0.4, 400)
    axes[0].plot(tt, -np.cos(2 * np.pi * tt), "k:", lw=1, label="linear theory")
    axes[0].set_ylabel("(x_c - L/2) / |x_c(0) - L/2|")
    axes[1].axhline(1.0, color="k", lw=0.8)
    axes[1].set_ylabel("wave energy / releasable energy")
    for ax in axes:
        ax.set_xlabel("t / T1")
        ax.legend(fontsize=7)
    rep.figure(fig, "sloshing.png", "Centre-of-mass swing and wave energy")
    plt.close(fig)


def headline(results):
    """The summary table's rows: period and amplitude of the finest deep-tank run."""
    runs = [m for m in results if m["depth_ratio"] == 0.5]
    if not runs:
        return []
    m = max(runs, key=lambda r: r["h_l0"])
    ok = abs(m["period"] - 1) <= 0.01 and m["amplitude"] >= 0.9 and m["growth"] <= 0.01
    return [("Free sloshing, first mode (linear theory)",
             f"h/L = 0.5, h/l0 = {m['h_l0']}: T / T1, amplitude at {PERIODS:g} T1, max growth",
             f"{m['period']:.3f}, {m['amplitude']:.2f}, {100 * m['growth']:+.1f}%",
             "1 +- 0.01, >= 0.9, <= +1%", ok)]
