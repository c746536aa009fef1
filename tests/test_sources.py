"""PPE source terms against independent references: the HS rate of the number density
against a finite difference of n itself, and the ECS terms' switching."""
import numpy as np
import pytest

from taichi_mps.solver import ops
from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID

from helpers import lattice


def _block(dim, seed, l0=0.1, jitter=0.15, scale=1.0):
    rng = np.random.default_rng(seed)
    side = 9 if dim == 2 else 6
    g = lattice(dim, side) * l0 * scale
    return g + rng.uniform(-jitter, jitter, g.shape) * l0, rng


def _number_density(x, re):
    """n_i = sum_{j != i} (re/r - 1) for r < re, brute force in float64."""
    r = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))
    w = np.where((r > 0) & (r < re), re / np.where(r > 0, r, 1.0) - 1.0, 0.0)
    return w.sum(1)


def _source_b(x, v, dim, l0, dt, source, **params):
    """b_i of the PPE (lap p = b) on active rows, and the active mask; ``params``: further
    solver parameters."""
    p = SolverParams(dim=dim, l0=l0, source=source, nu=0.0, **params)
    sim = Simulation(x, np.full(len(x), FLUID), p, [-1.0] * dim, [2.0] * dim)
    sim.rebuild_neighbours()
    sim.state.v.from_numpy(v)
    sim.kernels.number_density()
    sim.ppe.mark_rows(dt)
    sim.ppe.source(dt, source, True, p.gamma)
    n = len(x)
    b = -sim.ppe.rhs.to_numpy()[:n]
    active = sim.ppe.active.to_numpy()[:n].astype(bool)
    n0 = p.n0_nd
    sim.release()
    return b, active, n0


@pytest.mark.parametrize("dim", [2, 3])
def test_hs_source_is_the_exact_rate_of_the_number_density(dim, precision):
    """b_HS = -rho/(n0 dt) Dn/Dt with Dn/Dt the time derivative of n_i(t) = sum w(|r_ij(t)|)
    under r(t) = r + t u: checked against a central difference of a brute-force n (float64)."""
    l0, dt, rho, h = 0.1, 1e-3, 1000.0, 1e-6
    x, rng = _block(dim, 3)
    v = rng.normal(size=x.shape)
    b, active, n0 = _source_b(x, v, dim, l0, dt, "hs")
    re = 2.1 * l0
    rate_fd = (_number_density(x + h * v, re) - _number_density(x - h * v, re)) / (2 * h)
    want = -rho / (n0 * dt) * rate_fd
    assert active.sum() > 0.2 * len(x)
    tol = 1e-6 if precision == "f64" else 1e-4
    assert np.allclose(b[active], want[active], rtol=tol, atol=tol * np.abs(want).max())


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3D: slow (suite time)
def test_ecs_is_off_at_rest_and_stronger_than_hs_under_compression(dim, f64):
    """At rest on a compressed block the pnd source pushes (b != 0) but HS and ECS are zero
    (the ECS pnd term is weighted by |dt Dn/Dt|/n0); under a uniform compression u = -c x
    ECS adds to HS on every active row (same sign, larger magnitude)."""
    l0, dt = 0.1, 1e-3
    x, _ = _block(dim, 4, jitter=0.0, scale=0.97)
    zero = np.zeros_like(x)
    b_pnd, active, _ = _source_b(x, zero, dim, l0, dt, "pnd")
    assert np.abs(b_pnd[active]).min() > 0
    for source in ("hs", "ecs"):
        b, active, _ = _source_b(x, zero, dim, l0, dt, source)
        assert np.abs(b[active]).max() == 0.0, source
    u = -0.5 * (x - x.mean(0))
    b_hs, active, _ = _source_b(x, u, dim, l0, dt, "hs")
    b_ecs, _, _ = _source_b(x, u, dim, l0, dt, "ecs")
    assert (b_hs[active] < 0).all()                      # compression: lap p < 0, p > 0
    assert (b_ecs[active] < b_hs[active]).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_divergence_source_is_the_guarded_corrected_divergence(dim, f64):
    """The divergence source is rho/dt times the corrected divergence (eq. 22 with eq. 17) under
    numerics.guard: on a jittered block (its faces one-sided) it equals the operator's own
    divergence at that guard, and two guards differ on the block's faces, so the check can
    tell them apart."""
    l0, dt, rho = 0.1, 1e-3, 1000.0
    x, rng = _block(dim, 5, jitter=0.1)
    v = rng.normal(size=x.shape)

    b, active, _ = _source_b(x, v, dim, l0, dt, "divergence", guard=0.5)
    div = ops.divergence(x, v, l0, method="corrected", guard=0.5)
    div_strict = ops.divergence(x, v, l0, method="corrected", guard=0.99)
    assert active.sum() > 0.2 * len(x)
    scale = rho / dt * np.abs(div[active]).max()
    assert np.abs(b[active] - rho / dt * div[active]).max() < 1e-8 * scale
    assert np.abs(div[active] - div_strict[active]).max() > 1e-3 * np.abs(div[active]).max()



def _wendland_density(x, re):
    """sum_{j != i} (1 - q)^4 (1 + 4 q), q = r / re < 1, brute force in float64."""
    q = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1)) / re
    return np.where((q > 0) & (q < 1), (1 - q) ** 4 * (1 + 4 * q), 0.0).sum(1)


@pytest.mark.parametrize("dim", [2, 3])
def test_wendland_pnd_source_against_brute_force(dim, precision):
    """With ``pnd_kernel = "wendland"`` the pnd source is -gamma rho/dt^2 (n_W - n0_W)/n0_W with
    n_W Wendland's C2 density at re_lap (brute force, float64) and n0_W its ideal-lattice value
    (an interior site of a large lattice).  Why it exists, the disorder bias of each weight:
    ``benchmarks/density_bias.py``."""
    l0, dt, rho, gamma = 0.1, 1e-3, 1000.0, 0.2
    x, _ = _block(dim, 5)
    b, active, _ = _source_b(x, np.zeros_like(x), dim, l0, dt, "pnd", gamma=gamma, pnd_kernel="wendland")
    p = SolverParams(dim=dim, l0=l0, source="pnd", pnd_kernel="wendland")
    re = 3.1 * l0
    want = -gamma * rho / dt ** 2 * (_wendland_density(x, re) - p.n0_smooth) / p.n0_smooth
    assert active.sum() > 0.1 * len(x)
    tol = 1e-9 if precision == "f64" else 1e-4
    assert np.allclose(b[active], want[active], rtol=tol, atol=tol * np.abs(want).max())
    g = lattice(dim, 9 if dim == 2 else 7)
    centre = np.all(np.abs(g - g.mean(0)) < 0.6, axis=1)
    assert _wendland_density(g * l0, re)[centre] == pytest.approx(p.n0_smooth, rel=1e-12)
