"""Onset of a dam break: the released column's pressure and acceleration against potential flow.

A rectangular column of water, height H and length L, stands on a rigid floor against a
rigid back wall; its other vertical face (the "gate") is released at t = 0.  At t = 0+ the
fluid is at rest, so the Euler equations reduce to rho a = -grad p + rho g with div a = 0:
the pressure is harmonic, zero on the free faces, and its normal derivative on a rigid wall
balances gravity there.  With xi the distance from the gate into the column (0 <= xi <= L)
and y the height above the floor, write p = rho g (H - y) + q; then q is harmonic with

    q = -rho g (H - y) on the gate (xi = 0),   q = 0 on the surface (y = H),
    dq/dy = 0 on the floor (y = 0),            dq/dxi = 0 on the back wall (xi = L),

whose solution by separation of variables (the small-time dam-break solution of Penney &
Thornhill 1952, Phil. Trans. R. Soc. A 244; Korobkin & Yilmaz 2009, J. Eng. Math. 63) is

    q = sum_n A_n cos(k_n y) cosh(k_n (L - xi)) / cosh(k_n L),
    k_n = (2n + 1) pi / (2H),   A_n = -2 rho g / (H k_n^2)

(the A_n are the cosine coefficients of -rho g (H - y) on [0, H]), and the acceleration is
a = -grad q / rho (the hydrostatic part cancels gravity).  The series converges like 1/k^2
for p and like 1/k for a; TERMS terms are summed, the hyperbolic ratios in their decaying
exponential form so that no term overflows.

What is measured (:func:`measure`): the column built as a scene builds it (cell-centred
lattice, faces at the block's edges, wall and dummy layers) in a tank three times its length,
stepped with the package default method (or the settings given) at a fixed dt.  After
STEPS steps (t = STEPS dt, 0.07 sqrt(H/g): displacements ~1e-3 H, the solution is still the
t = 0+ one) the pressure of every interior fluid particle (at least 2.1 l0 from the free faces)
and of the floor's wall particles under the column (the series is even in y, so it continues
below the floor) is compared with the series at its position, and so is each particle's
acceleration, (v(t) - v(t/2)) / (t/2), which leaves out the first steps' transient while the
pressure builds up and the top layer settles onto the one below it.  Errors are in rho g H
(pressure) and g (acceleration); the top layer (the Dirichlet surface) is reported on its own.

The free faces are taken where the block's edges are (the still surface at H), the
convention of the wall loads (``validate forces``); the surface particles' Dirichlet p = 0
sits l0/2 inside them, an O(l0) difference that the resolution study shows converging.
"""
import numpy as np

from ..scene import geometry as builder
from ..solver.params import SolverParams
from ..solver.simulation import Simulation
from ..state import FLUID, WALL
from .report import Report

RHO, G = 1000.0, 9.81
HEIGHT = 0.2            # m; the column's length is ASPECT H, a 3D slab WIDTH_LAYERS l0 wide
ASPECT = 2.0
WIDTH_LAYERS = 8
DT = 1.0e-3             # s: 0.007 sqrt(H/g)
STEPS = 10
TERMS = 400
INTERIOR = 2.1          # l0 from the free faces: the interior particles
# (dim, H / l0) of the resolution study, coarse to fine; quick: the first of each dim
STUDY = ((2, 10), (2, 20), (2, 40), (3, 10), (3, 20))


def potential_flow(xi, y, H, L, rho=RHO, g=G, terms=TERMS):
    """The t = 0+ field of the released column: (p, a_xi, a_y) at distance ``xi`` from the
    gate and height ``y`` (arrays of one shape); a_xi points away from the gate."""
    xi = np.asarray(xi, float)[None]
    y = np.asarray(y, float)[None]
    k = ((2 * np.arange(terms) + 1) * np.pi / (2 * H)).reshape((-1,) + (1,) * (xi.ndim - 1))
    a = -2 * rho * g / (H * k * k)
    den = 1 + np.exp(-2 * k * L)
    c = (np.exp(-k * xi) + np.exp(-k * (2 * L - xi))) / den      # cosh(k(L - xi)) / cosh(kL)
    s = (np.exp(-k * xi) - np.exp(-k * (2 * L - xi))) / den      # sinh(k(L - xi)) / cosh(kL)
    q = (a * np.cos(k * y) * c).sum(0)
    dq_dxi = (a * np.cos(k * y) * (-k) * s).sum(0)
    dq_dy = (a * (-k) * np.sin(k * y) * c).sum(0)
    return rho * g * (H - y[0]) + q, -dq_dxi / rho, -dq_dy / rho


def column(dim, l0, H=HEIGHT, aspect=ASPECT):
    """(x, kind, lo, hi, L): the column against the tank's wall at x = 0, its gate at x = L, in
    a tank 3 L long (and WIDTH_LAYERS l0 wide in 3D: side walls, so the flow stays plane)."""
    L = aspect * H
    span = [3 * L] + [WIDTH_LAYERS * l0] * (dim - 2)
    fluid = builder.fluid_box([0.0] * dim, [L] + span[1:] + [H], l0)
    walls = builder.tank([0.0] * dim, span + [1.5 * H], l0)
    x, kind = builder.combine(fluid, walls)
    lo = [-6 * l0] * dim
    hi = [s + 6 * l0 for s in span] + [2.5 * H]
    return x, kind, lo, hi, L


def measure(dim, l0, method="default", H=HEIGHT, dt=DT, steps=STEPS):
    """Errors of one run against :func:`potential_flow` (see the module docstring): RMS and max
    of the interior pressure, the floor pressure's mean and RMS [rho g H], the interior and
    top-layer acceleration RMS [g], particles and CG iterations."""
    x, kind, lo, hi, L = column(dim, l0, H)
    physics = dict(rho=RHO, gravity=(0.0,) * (dim - 1) + (-G,))
    sim = Simulation(x, kind, SolverParams.for_method(method, dim, l0, **physics), lo, hi)
    try:
        for k in range(steps):
            info = sim.step(dt)
            if k + 1 == steps // 2:
                v_half = sim.to_numpy()["v"]
        s = sim.to_numpy()
    finally:
        sim.release()
    t_half = dt * (steps - steps // 2)
    fluid = s["kind"] == FLUID
    xf = s["x"][fluid]
    xi, y = L - xf[:, 0], xf[:, -1]
    p_ref, a_xi, a_y = potential_flow(xi, y, H, L)
    acc = (s["v"][fluid] - v_half[fluid]) / t_half
    err_a = np.hypot(-acc[:, 0] - a_xi, acc[:, -1] - a_y) / G
    err_p = (s["p"][fluid] - p_ref) / (RHO * G * H)
    inner = (xi > INTERIOR * l0) & (y < H - INTERIOR * l0)
    top = y > H - l0
    # the first wall layer under the column (between the 3D slab's side walls)
    xw = s["x"]
    floor = ((s["kind"] == WALL) & (np.abs(xw[:, -1] + 0.5 * l0) < 1e-6 * l0) & (xw[:, 0] > 0) & (xw[:, 0] < L)
             & np.all((xw[:, 1:-1] > 0) & (xw[:, 1:-1] < WIDTH_LAYERS * l0), axis=1))
    p_floor = potential_flow(L - xw[floor, 0], xw[floor, -1], H, L)[0]
    err_floor = (s["p"][floor] - p_floor) / (RHO * G * H)

    def rms(e):
        return float(np.sqrt((e ** 2).mean()))

    return dict(dim=dim, l0=l0, fluid=int(fluid.sum()), cg=int(info.solve.iterations),
                p_rms=rms(err_p[inner]), p_max=float(np.abs(err_p[inner]).max()),
                floor_mean=float(err_floor.mean()), floor_rms=rms(err_floor),
                a_rms=rms(err_a[inner]), top_rms=rms(err_a[top]),
                floor=(L - xw[floor, 0], s["p"][floor] / (RHO * G * H), p_floor / (RHO * G * H)))


def study(quick=False):
    """[(method label, measure(...))] over STUDY (quick: the coarsest of each dim), for the
    package default and, as the contrast, the ``classical`` preset."""
    cases = [c for c in STUDY if not quick or c[1] == min(n for d, n in STUDY if d == c[0])]
    return [(method, measure(dim, HEIGHT / n, method)) for method in ("default", "classical") for dim, n in cases]


def orders(results):
    """{(label, dim, H/l0): observed order of p_rms against the next coarser run of that method
    and dim}."""
    out = {}
    prev = {}
    for label, m in results:
        key = (label, m["dim"])
        n = round(HEIGHT / m["l0"])
        if key in prev:
            n0, e0 = prev[key]
            out[(label, m["dim"], n)] = float(np.log(e0 / m["p_rms"]) / np.log(n / n0))
        prev[key] = (n, m["p_rms"])
    return out


def run(out_dir, quick=False, plots=True):
    rep = Report(out_dir, "Onset of a dam break: the released column against potential flow")
    rep.text(f"A column H = {HEIGHT} m high and {ASPECT:g} H long against a wall, released at t = 0 "
             f"(3D: a slab {WIDTH_LAYERS} l0 wide between side walls), stepped at dt = {DT:g} s for {STEPS} "
             f"steps (t = {STEPS * DT:g} s = {STEPS * DT / np.sqrt(HEIGHT / G):.2f} sqrt(H/g)), against the "
             "t = 0+ potential-flow solution (Penney & Thornhill 1952; Korobkin & Yilmaz 2009: the series "
             "in `taichi_mps/validate/onset.py`). Pressure errors in rho g H over the interior fluid "
             f"(>= {INTERIOR} l0 from the free faces) and the floor's wall particles under the column; "
             "acceleration errors |a - a_ref| in g over the second half of the steps, interior and top "
             "layer. Free faces at the block's edges (the still surface at H).")
    results = study(quick)
    order = orders(results)
    rows = []
    for label, m in results:
        n = round(HEIGHT / m["l0"])
        o = order.get((label, m["dim"], n))
        rows.append([label, f"{m['dim']}D", str(n), str(m["fluid"]), str(m["cg"]), f"{m['p_rms']:.4f}",
                     f"{m['p_max']:.4f}", f"{m['floor_mean']:+.4f}", f"{m['floor_rms']:.4f}", f"{m['a_rms']:.4f}",
                     f"{m['top_rms']:.4f}", "" if o is None else f"{o:.2f}"])
    rep.table("Errors against the potential-flow solution",
              ["method", "dim", "H / l0", "fluid", "CG it (last step)", "p RMS interior", "p max interior",
               "floor p mean", "floor p RMS", "a RMS interior [g]", "a RMS top layer [g]", "order (p RMS)"], rows)
    if plots:
        _plot(rep, results)
    rep.write()
    return rep, results


def _plot(rep, results):
    plt = rep.pyplot()
    if plt is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100, constrained_layout=True)
    for ax, dim in zip(axes, (2, 3)):
        ref = None
        for label, m in results:
            if m["dim"] != dim:
                continue
            # one point per distance: the 3D floor's row across the slab averaged
            xi, inv = np.unique(np.round(m["floor"][0] / m["l0"], 6), return_inverse=True)
            xi = xi * m["l0"]
            p, pr = (np.bincount(inv, v) / np.bincount(inv) for v in m["floor"][1:])
            ax.plot(xi / HEIGHT, p, "o-" if label == "default" else "x--", ms=3,
                    label=f"{label}, H/l0 = {round(HEIGHT / m['l0'])}")
            ref = (xi, pr) if ref is None or len(xi) > len(ref[0]) else ref
        if ref is not None:
            ax.plot(ref[0] / HEIGHT, ref[1], "k-", lw=2, label="potential flow (finest run's wall particles)")
        ax.set_xlabel("distance from the gate / H")
        ax.set_ylabel("floor pressure / rho g H")
        ax.set_title(f"{dim}D, t = {STEPS * DT:g} s")
        ax.legend(fontsize=7)
    rep.figure(fig, "onset_floor.png", "Floor pressure under the released column")
    plt.close(fig)


def headline(results):
    """The summary table's rows (:mod:`.summary`): the default's interior pressure and
    acceleration at the finest lattice of each dimension."""
    out = []
    for dim in (2, 3):
        runs = [m for label, m in results if label == "default" and m["dim"] == dim]
        if not runs:
            continue
        m = min(runs, key=lambda r: r["l0"])
        n = round(HEIGHT / m["l0"])
        out.append(("t = 0+ potential flow (Penney & Thornhill 1952)",
                    f"{dim}D H/l0 = {n}: interior p RMS [rho g H] / a RMS [g]",
                    f"{m['p_rms']:.4f} / {m['a_rms']:.3f}", "<= 0.01 / <= 0.05",
                    m["p_rms"] <= 0.01 and m["a_rms"] <= 0.05))
    return out
