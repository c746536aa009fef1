"""Hydrostatic tanks against rho g H.

Reference: surface particles are Dirichlet p = 0 at their centres, H - l0/2, and the probe
is the first-layer wall particle at -l0/2, so the discrete hydrostatic pressure at the
probe is rho g H exactly, H being the still-water depth (the seed paper's reference).
"""
import numpy as np
import pytest

from taichi_mps.state import FLUID

from helpers import bottom_probe, make_sim, tank_2d, tank_3d


def run_tank(case, width, depth, until):
    x, kind, p, lo, hi = case
    sim = make_sim(case)
    probe = bottom_probe(x, kind, p.l0, width, p.dim)
    ref = p.rho * abs(p.gravity[-1]) * depth
    ratio, iters, converged = [], [], []
    while sim.time < until - 1e-9:
        info = sim.step()
        ratio.append(sim.state.p[probe] / ref)
        iters.append(info.solve.iterations)
        converged.append(info.solve.converged)
    return sim, np.array(ratio), np.array(iters), np.array(converged)


@pytest.mark.parametrize("pressure_gradient", ["corrected", "standard"])
def test_2d_tank_divergence_corrected_source(precision, pressure_gradient):
    """The seed paper's method (case 3), with its standard force and with the corrected one."""
    width = depth = 0.3
    case = tank_2d(l0=0.025, width=width, depth=depth, dt=2e-3, method="iribe_nakaza_3",
                   pressure_gradient=pressure_gradient)
    sim, ratio, iters, converged = run_tank(case, width, depth, until=1.0)
    half = ratio[len(ratio) // 2:]
    d = sim.to_numpy()
    n_fluid = int((case[1] == FLUID).sum())
    assert np.all(np.isfinite(d["x"])) and np.all(np.isfinite(d["p"]))
    assert int((d["kind"] == FLUID).sum()) == n_fluid and sim.removed == 0
    assert converged.all()
    assert abs(half.mean() - 1.0) < 0.05, (half.mean(), half.std())
    assert 5 < iters.mean() < 200


@pytest.mark.parametrize("method, std_limit", [
    ("default", 0.02),      # measured std 0.0039 (mean 1.031) here
    ("classical", 0.2),     # measured std 0.138 (mean 0.994): the pnd source's noise
    pytest.param("iribe_nakaza_3", 0.05, marks=pytest.mark.slow),   # slow (suite time)
])
def test_3d_tank(f64, method, std_limit):
    width = depth = 0.3
    case = tank_3d(l0=0.05, width=width, depth=depth, dt=2e-3, method=method)
    sim, ratio, iters, converged = run_tank(case, width, depth, until=0.4)
    half = ratio[len(ratio) // 2:]
    assert converged.all() and sim.removed == 0
    assert np.all(np.isfinite(sim.state.x.to_numpy()))
    assert abs(half.mean() - 1.0) < 0.05 and half.std() < std_limit, (half.mean(), half.std())
