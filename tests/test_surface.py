"""Free-surface detection: the number-density criterion n* < beta n0 and the scan cone
numerics.surface_cone, on lattice blocks with known surfaces; the pressure force a flat
surface's top layer gets."""
import numpy as np
import pytest

from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID

from helpers import lattice, moment_matrix, pressured_sim


def _flags(dim, scale, l0=0.1, cone=False, hole=False, jitter=0.0, seed=0):
    """Surface flags of a cubic lattice block (spacing scale*l0) by depth below its faces;
    ``hole`` removes the centre particle, ``jitter`` moves every particle by up to that many
    l0 per axis (uniform)."""
    side = 9 if dim == 2 else 7
    idx = lattice(dim, side)
    if hole:
        idx = idx[~np.all(idx == side // 2, axis=1)]
    x = idx * l0 * scale + np.random.default_rng(seed).uniform(-jitter, jitter, idx.shape) * l0
    s = _surface(x, SolverParams(dim=dim, l0=l0, surface_cone=cone), -1.0, 2.0)
    depth = np.minimum(idx, side - 1 - idx).min(1)
    return s, depth


def _surface_kinds(x, kind, p, lo, hi):
    """The PPE's free-surface flags of every particle at ``x`` with kinds ``kind`` (domain
    [lo, hi] per axis)."""
    sim = Simulation(x, kind, p, [lo] * p.dim, [hi] * p.dim)
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(1e-3)
    s = sim.ppe.surface.to_numpy()[:len(x)]
    sim.release()
    return s


def _surface(x, p, lo, hi):
    """The PPE's free-surface flags of fluid particles at ``x`` (domain [lo, hi] per axis)."""
    return _surface_kinds(x, np.full(len(x), FLUID), p, lo, hi)


@pytest.mark.parametrize("dim", [2, 3])
def test_scan_cone_keeps_every_face_and_clears_a_vacancy(dim, f64):
    """A vacancy in the bulk: its neighbours fall below beta n0 and the density criterion
    makes them Dirichlet rows; the scan cone (Marrone et al. 2010) sees the particles beyond
    the vacancy and keeps them interior, while every face particle of the block stays free
    surface (its cone is empty)."""
    s, depth = _flags(dim, 1.0, hole=True)
    assert s[depth >= 1].sum() >= 2 * dim          # what the cone is for
    s, depth = _flags(dim, 1.0, hole=True, cone=True)
    assert s[depth == 0].all()
    assert s[depth >= 1].sum() == 0


def test_scan_cone_leaves_a_sparse_particle_free_surface(f64):
    """Below the smallest eigenvalue 0.2 there is no normal to scan along: a filament one
    particle thick (four in a row, l0 apart) stays free surface, although the cone of its
    second particle, pointing along the row towards the shorter end, holds the first one; and
    a lone particle stays free surface."""
    x = np.array([[0.5, 0.5], [0.6, 0.5], [0.7, 0.5], [0.8, 0.5], [1.5, 1.5]])
    s = _surface(x, SolverParams(dim=2, l0=0.1, surface_cone=True), -1.0, 3.0)
    assert s.all(), s


def _correction_push(x, pv, flags, l0=0.1, dt=1e-3, **params):
    """The velocity change of the correction step (u' = -dt/rho grad p) on an all-fluid
    cloud with pressures ``pv`` and free-surface flags ``flags`` (as the PPE marks them);
    ``params``: further solver parameters."""
    sim = pressured_sim(x, np.full(len(x), FLUID), SolverParams(dim=x.shape[1], l0=l0, nu=0.0, **params),
                        pv, flags)
    sim.state.v.fill(0)
    sim.kernels.correct(dt)
    dv = sim.state.v.to_numpy()[:len(x)]
    sim.release()
    return dv


def _lattice(dim, side, l0=0.1):
    idx = lattice(dim, side)
    return idx, idx * l0


def _top_row_push(dim, l0=0.1, **params):
    """rho du/dt / G (the upward push, in units of the hydrostatic gradient) of the correction
    step on a fluid lattice block whose top layer is flagged free surface (Dirichlet, p = 0)
    under the hydrostatic field p = G (y_top - y), for the top layer's particles away from the
    block's sides and for the interior ones."""
    side = 9 if dim == 2 else 7
    idx, x = _lattice(dim, side, l0)
    G, rho, dt = 9810.0, 1000.0, 1e-3
    top = idx[:, -1] == side - 1
    push = rho * _correction_push(x, G * (x[:, -1].max() - x[:, -1]), top, l0, dt, **params) / dt / G
    # away from the sides by more than the gradient radius (2.1 l0): a flat surface's particle
    away = np.all((idx[:, :-1] >= 3) & (idx[:, :-1] <= side - 4), axis=1)
    interior = away & (idx[:, -1] >= 3) & (idx[:, -1] <= side - 4)
    return push[top & away], push[interior]


@pytest.mark.parametrize("dim", [2, 3])
def test_a_flat_surface_gets_half_the_hydrostatic_gradient(dim, precision):
    """Under p = G (y_top - y), the pressure force gives a flat free surface's top particle
    exactly half the gradient (its neighbours fill the half-space below and the guard rejects
    its moment matrix, so it gets the standard form), and nothing along the surface; the
    interior, whose corrected gradient is exact for a linear field, gets all of it.  The top
    layer thus needs twice the hydrostatic gradient to stay up: the bias of the still-water
    pressure at the surface (about rho g l0 / 2 over the column)."""
    tol = 1e-9 if precision == "f64" else 1e-4
    top, inner = _top_row_push(dim)
    assert len(top) > 0 and len(inner) > 0
    np.testing.assert_allclose(top[:, -1], 0.5, atol=tol)
    np.testing.assert_allclose(top[:, :-1], 0.0, atol=tol)
    np.testing.assert_allclose(inner[:, -1], 1.0, atol=tol)
    np.testing.assert_allclose(inner[:, :-1], 0.0, atol=tol)


@pytest.mark.parametrize("dim", [2, 3])
def test_force_support_corrects_a_flat_surface_and_not_a_spray_particle(dim, precision):
    """With the guard down to 1e-3 and ``force_support`` 0.4, the flat surface's top particle
    (half a neighbourhood: min eig(d C/n0) = 0.5) gets the corrected, exact gradient of the
    linear field, and the interior too; a spray particle with two far neighbours (isotropic
    enough for the guard, min eig(d C/n0) ~ 0.1) gets the standard form, as numpy computes it
    (brute force), while without ``force_support`` it would get the corrected one."""
    tol = 1e-9 if precision == "f64" else 1e-4
    top, inner = _top_row_push(dim, guard=1e-3, force_support=0.4)
    np.testing.assert_allclose(top[:, -1], 1.0, atol=tol)
    np.testing.assert_allclose(inner[:, -1], 1.0, atol=tol)
    l0, dt, rho = 0.1, 1e-3, 1000.0
    x = np.zeros((dim, dim))
    for k in range(1, dim):
        x[k, k - 1] = (1.5 + 0.4 * (k - 1)) * l0      # one neighbour along each of dim-1 axes
    x = np.vstack([x, [[0.0] * (dim - 1) + [1.9 * l0]]])  # and one along the last, far
    pv = np.array([0.0] + [1000.0 * (k + 1) for k in range(len(x) - 1)])
    flags = np.zeros(len(x), np.int32)
    nb, wr, C = moment_matrix(x, 0, 2.1 * l0)
    terms = ((pv[nb] - pv[nb].min(initial=pv[0]))[:, None] * wr[:, None] * (x[nb] - x[0])).sum(0)
    n0 = SolverParams(dim=dim, l0=l0).n0_grad
    assert np.linalg.eigvalsh(C / n0).min() * dim < 0.4
    standard = dim / n0 * terms
    corrected = np.linalg.solve(C, terms)
    for support, want in ((0.4, standard), (0.0, corrected)):
        dv = _correction_push(x, pv, flags, l0, dt, guard=1e-3, force_support=support)
        np.testing.assert_allclose(-rho * dv[0] / dt, want, rtol=tol, atol=tol * np.abs(want).max())
