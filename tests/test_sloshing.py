"""Linear sloshing in a 2D rectangular tank, the package default method against the analytic
period of the first standing mode.

Tank of width L, still depth h, initial surface eta(x, 0) = a cos(k x), k = pi/L, at rest:
linear potential theory (the dispersion relation of gravity waves on depth h; the tank's walls
select k = pi/L for the first mode) gives omega^2 = g k tanh(k h), T = 2 pi / omega.  The fluid's centre of mass x_c(t)
swings about L/2 with that period (the mode moves water from one side to the other), so T is
twice the time between the first and third crossings of x_c = L/2 (interpolated between
steps).  a = 0.1 h (k a = 0.16, weakly nonlinear).

In 3D the same section is extruded over a width W = 0.1 m between side walls (the mode does
not depend on y).

Measured (2 vCPUs, f64): 2D T/T_lin = 0.949 at h/l0 = 20, 0.975 at h/l0 = 40 -- the error
halves with l0, first order -- and 3D 0.956 at h/l0 = 10 (1,000 fluid particles); the swing's
amplitude falls at every half period (no energy is created).
"""
import numpy as np
import pytest

from taichi_mps.scene import geometry as builder
from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID

L, H, G = 0.4, 0.2, 9.81
W = 0.1  # the 3D tank's width
A = 0.1 * H


def linear_period():
    k = np.pi / L
    return 2.0 * np.pi / np.sqrt(G * k * np.tanh(k * H))


def slosh(l0, dim=2, periods=1.4):
    """(crossing times of x_c = L/2, |x_c - L/2| at the turning points between them) of the
    first mode released from rest, run for ``periods`` linear periods."""
    k = np.pi / L
    width = [W] if dim == 3 else []
    xf, _ = builder.fluid_box([0.0] * dim, [L] + width + [H + A], l0)
    xf = xf[xf[:, -1] < H + A * np.cos(k * xf[:, 0])]
    xw, kw = builder.tank([0.0] * dim, [L] + width + [H + 0.2], l0)
    x = np.vstack([xf, xw])
    kind = np.concatenate([np.full(len(xf), FLUID), kw])
    sim = Simulation(x, kind, SolverParams(dim=dim, l0=l0, dt=0.1 * l0), [-0.1] * dim,
                     [L + 0.1] + [W + 0.1 for _ in width] + [H + 0.4])
    t, d = [0.0], [xf[:, 0].mean() - L / 2]

    def record(s, info):
        st = s.to_numpy()
        t.append(s.time)
        d.append(st["x"][st["kind"] == FLUID, 0].mean() - L / 2)

    try:
        sim.run(until=periods * linear_period(), callback=record)
    finally:
        sim.release()
    t, d = np.asarray(t), np.asarray(d)
    k = np.flatnonzero(d[:-1] * d[1:] < 0)
    crossings = t[k] - d[k] * (t[k + 1] - t[k]) / (d[k + 1] - d[k])
    bounds = np.concatenate([[0], k + 1, [len(d)]])
    swings = [np.abs(d[a:b]).max() for a, b in zip(bounds[:-1], bounds[1:])]
    return crossings, np.asarray(swings)


@pytest.mark.parametrize("dim,l0", [(2, 0.01), pytest.param(3, 0.02, marks=pytest.mark.slow)])  # 3D: suite time
def test_first_mode_period_is_the_linear_theorys(f64, dim, l0):
    """h/l0 = 20 (2D) and 10 (3D): the period within 6% of 2 pi/sqrt(g k tanh kh) (measured
    0.949 and 0.956), the first crossing near T/4, and every half swing smaller than the one
    before."""
    crossings, swings = slosh(l0, dim)
    T = linear_period()
    assert len(crossings) >= 3
    assert abs((crossings[2] - crossings[0]) / T - 1.0) < 0.06
    assert abs(crossings[0] / T - 0.25) < 0.03
    assert np.all(np.diff(swings) < 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("dim,l0", [(2, 0.01), (3, 0.02)])
def test_sloshing_period_converges(f64, dim, l0):
    """Halving l0 (2D h/l0 = 20 -> 40, 3D 10 -> 20) brings the period at least 1.6 times closer
    to the linear theory's, and within 3% (measured 2D 5.1% -> 2.5%, 3D 4.4% -> 1.6%; the 3D
    pair 6 min here)."""
    T = linear_period()
    err = []
    for h in (l0, l0 / 2):
        c, _ = slosh(h, dim)
        err.append(abs((c[2] - c[0]) / T - 1.0))
    assert err[1] < 0.03 and err[1] * 1.6 < err[0]


def test_validate_sloshing_reads_period_amplitude_and_energy_terms(f64):
    """The `validate sloshing` harness on a coarse tank (h/l0 = 10, a = 0.2 h: two spacings; 1.5 periods): the period
    from the centre of mass's crossings within 8% of T1 (the test above measures the method),
    the amplitude ratio a swing's (between 0 and 1.2), the released energy the analytic
    rho g a^2 L / 4 within the lattice's resolution, and the per-term energies summing to the
    measured E - E0 at 1.5 T1 (the report's columns are one budget)."""
    from taichi_mps.validate import sloshing

    m = sloshing.measure(0.5, 10, periods=1.5, amplitude=0.2)
    assert m["status"] == "completed"
    assert abs(m["period"] - 1.0) < 0.08
    assert 0.0 < m["amplitude"] < 1.2
    a = 0.2 * 0.5 * sloshing.LENGTH
    assert m["released"] == pytest.approx(1000.0 * 9.81 * a ** 2 * sloshing.LENGTH / 4, rel=0.25)
    raw = sum(v for k, v in m["terms"].items() if k != "projection")
    assert raw == pytest.approx(m["energy"] - 1.0, abs=1e-9)
    assert m["terms"]["projection"] == pytest.approx(m["terms"]["gravity_viscosity"] + m["terms"]["pressure"])
    with pytest.raises(ValueError, match="below the lattice"):
        sloshing.measure(0.5, 10, amplitude=0.05)   # a = l0 / 2: the lattice is flat
