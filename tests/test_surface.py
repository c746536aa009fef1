"""Free-surface detection: the number-density criterion n* < beta n0, the moment-matrix
(shape) criterion numerics.surface_eigen and the scan cone numerics.surface_cone, on lattice
blocks with known surfaces."""
import numpy as np
import pytest

from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import DUMMY, FLUID, WALL

from helpers import lattice, moment_matrix, pressured_sim


def _flags(dim, scale, surface_eigen, l0=0.1, cone=False, hole=False, jitter=0.0, seed=0):
    """Surface flags of a cubic lattice block (spacing scale*l0) by depth below its faces;
    ``hole`` removes the centre particle, ``jitter`` moves every particle by up to that many
    l0 per axis (uniform)."""
    side = 9 if dim == 2 else 7
    idx = lattice(dim, side)
    if hole:
        idx = idx[~np.all(idx == side // 2, axis=1)]
    x = idx * l0 * scale + np.random.default_rng(seed).uniform(-jitter, jitter, idx.shape) * l0
    s = _surface(x, SolverParams(dim=dim, l0=l0, surface_eigen=surface_eigen, surface_cone=cone), -1.0, 2.0)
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


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3D: slow (suite time)
def test_shape_criterion_finds_a_compressed_surface_and_nothing_inside(dim, f64):
    """Compressed by 10%, a 3D block's faces are no longer below beta n0 (most of them read
    as interior by the density criterion); the shape criterion still finds (nearly) every
    face particle, and no particle one layer in or deeper, compressed or not."""
    for scale in (1.0, 0.9):
        s, depth = _flags(dim, scale, 0.85)
        assert s[depth == 0].mean() >= 0.99, (scale, s[depth == 0].mean())
        assert s[depth >= 1].sum() == 0
    s_density, depth = _flags(dim, 0.9, 0.0)
    if dim == 3:
        assert s_density[depth == 0].mean() < 0.5   # what the shape criterion is for
    assert s_density[depth >= 1].sum() == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_scan_cone_keeps_every_face_and_clears_a_vacancy(dim, f64):
    """A vacancy in the bulk: its neighbours fall below beta n0 and the density criterion
    makes them Dirichlet rows; the scan cone (Marrone et al. 2010) sees the particles beyond
    the vacancy and keeps them interior, while every face particle of the block stays free
    surface (its cone is empty), also compressed by 10% with the shape criterion on."""
    s, depth = _flags(dim, 1.0, 0.0, hole=True)
    assert s[depth >= 1].sum() >= 2 * dim          # what the cone is for
    s, depth = _flags(dim, 1.0, 0.0, hole=True, cone=True)
    assert s[depth == 0].all()
    assert s[depth >= 1].sum() == 0
    s, depth = _flags(dim, 0.9, 0.85, cone=True)
    assert s[depth == 0].mean() >= 0.99, s[depth == 0].mean()
    assert s[depth >= 1].sum() == 0


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3D: slow (suite time)
def test_scan_cone_rejects_the_shape_criterions_false_interior_flags(dim, f64):
    """Disordered (every particle moved by up to 0.15 l0 per axis), the shape criterion at a
    strict threshold flags interior particles too; with the cone no particle two layers in or
    deeper is free surface, and the faces still are."""
    strict = 0.95
    s, depth = _flags(dim, 1.0, strict, jitter=0.15, seed=3)
    assert s[depth >= 2].sum() > 0
    s, depth = _flags(dim, 1.0, strict, jitter=0.15, seed=3, cone=True)
    assert s[depth >= 2].sum() == 0
    assert s[depth == 0].mean() >= 0.95, s[depth == 0].mean()


def test_scan_cone_leaves_a_sparse_particle_free_surface(f64):
    """Below the smallest eigenvalue 0.2 there is no normal to scan along: a filament one
    particle thick (four in a row, l0 apart) stays free surface, although the cone of its
    second particle, pointing along the row towards the shorter end, holds the first one; and
    a lone particle stays free surface."""
    x = np.array([[0.5, 0.5], [0.6, 0.5], [0.7, 0.5], [0.8, 0.5], [1.5, 1.5]])
    s = _surface(x, SolverParams(dim=2, l0=0.1, surface_cone=True), -1.0, 3.0)
    assert s.all(), s


def _correction_push(x, pv, flags, support, l0=0.1, dt=1e-3):
    """The velocity change of the correction step (u' = -dt/rho grad p) on an all-fluid
    cloud with pressures ``pv`` and free-surface flags ``flags`` (as the PPE marks them)."""
    sim = pressured_sim(x, np.full(len(x), FLUID), SolverParams(dim=x.shape[1], l0=l0, nu=0.0, surface_support=support),
                        pv, flags)
    sim.state.v.fill(0)
    sim.kernels.correct(dt)
    dv = sim.state.v.to_numpy()[:len(x)]
    sim.release()
    return dv


def _lattice(dim, side, l0=0.1):
    idx = lattice(dim, side)
    return idx, idx * l0


def _top_row_push(dim, support, l0=0.1):
    """rho du/dt / G (the upward push, in units of the hydrostatic gradient) of the correction
    step on a fluid lattice block whose top layer is flagged free surface (Dirichlet, p = 0)
    under the hydrostatic field p = G (y_top - y), for the top layer's particles away from the
    block's sides and for the interior ones."""
    side = 9 if dim == 2 else 7
    idx, x = _lattice(dim, side, l0)
    G, rho, dt = 9810.0, 1000.0, 1e-3
    top = idx[:, -1] == side - 1
    push = rho * _correction_push(x, G * (x[:, -1].max() - x[:, -1]), top, support, l0, dt) / dt / G
    # away from the sides by more than the gradient radius (2.1 l0): a flat surface's particle
    away = np.all((idx[:, :-1] >= 3) & (idx[:, :-1] <= side - 4), axis=1)
    interior = away & (idx[:, -1] >= 3) & (idx[:, -1] <= side - 4)
    return push[top & away], push[interior]


@pytest.mark.parametrize("dim", [2, 3])
def test_surface_support_carries_a_flat_surface_with_the_hydrostatic_gradient(dim, precision):
    """Under p = G (y_top - y), the standard force gives a flat free surface's top particle
    exactly half the gradient (its neighbours fill the half-space below), so the top layer
    needs twice the hydrostatic gradient to stay up; with numerics.surface_support = 2 it gets
    G along the normal and nothing along the surface, and the interior is untouched."""
    tol = 1e-9 if precision == "f64" else 1e-4
    top1, inner1 = _top_row_push(dim, 1.0)
    top2, inner2 = _top_row_push(dim, 2.0)
    assert len(top1) > 0 and len(inner1) > 0
    np.testing.assert_allclose(top1[:, -1], 0.5, atol=tol)
    np.testing.assert_allclose(top2[:, -1], 1.0, atol=tol)
    np.testing.assert_allclose(top2[:, :-1], 0.0, atol=tol)
    np.testing.assert_allclose(inner2, inner1, atol=tol)
    np.testing.assert_allclose(inner2[:, -1], 1.0, atol=tol)


@pytest.mark.parametrize("dim", [2, 3])
def test_surface_support_is_capped_at_a_corner(dim, f64):
    """A corner particle of a block has less than a half-space of neighbours (its smallest
    response is below 1/2); the factor stops at the cap, so it is pushed exactly twice as hard
    as by the standard force, not by the inverse of its response; nobody else changes."""
    from taichi_mps.mps.weights import lattice_constants

    idx, x = _lattice(dim, 7)
    pv = np.random.default_rng(3).uniform(500.0, 1000.0, len(x))
    corner = np.all(idx == 0, axis=1)
    # the corner's smallest response (numpy): below 1/2, so the cap is what sets the factor
    re = 2.1 * 0.1
    _, _, C = moment_matrix(x, int(np.flatnonzero(corner)[0]), re)
    assert np.linalg.eigvalsh(dim * C / lattice_constants(dim, 0.1, re).n0)[0] < 0.45
    pv[corner] = 0.0
    dv1, dv2 = (_correction_push(x, pv, corner, s) for s in (1.0, 2.0))
    np.testing.assert_allclose(dv2[corner], 2.0 * dv1[corner], rtol=1e-12)
    np.testing.assert_array_equal(dv2[~corner], dv1[~corner])


def _wall_slab(dim, l0):
    """Two wall layers over two dummy layers, l0 apart, top wall layer at height 0."""
    side = 11 if dim == 2 else 7
    idx = lattice(dim - 1, side)
    pts, kinds = [], []
    for layer, k in ((0, WALL), (1, WALL), (2, DUMMY), (3, DUMMY)):
        pts.append(np.hstack([idx * l0, np.full((len(idx), 1), -layer * l0)]))
        kinds.append(np.full(len(idx), k))
    return np.vstack(pts), np.concatenate(kinds), (side - 1) * l0 / 2


@pytest.mark.parametrize("dim", [2, 3])
def test_spray_surface_frees_a_lone_droplet_at_a_wall_and_nothing_else(dim, f64):
    """A lone fluid particle in a gap of the wall's top layer (between two wall particles in
    2D, 0.3 l0 above them; at the centre of four in 3D, in their plane: more than 0.5 l0 from
    each, where the wall collision at 0.5 l0 lets it come) reaches n* >= beta n0 from the
    wall and dummy particles alone, so n* does not free it and the PPE would give it the
    pressure of its approach against a rigid wall; with numerics.spray_surface it is free
    surface.  Two fluid particles side by side there keep their flags, and so does every
    particle of a fluid block on the wall."""
    l0 = 0.1
    wx, wk, mid = _wall_slab(dim, l0)
    c = np.full(dim, mid + 0.5 * l0)
    c[-1] = 0.3 * l0 if dim == 2 else 0.0
    lone = np.vstack([wx, c[None]])
    lone_k = np.concatenate([wk, [FLUID]])
    base = SolverParams(dim=dim, l0=l0)
    on = base.with_(spray_surface=True)
    assert _surface_kinds(lone, lone_k, base, -1.0, 2.0)[-1] == 0  # what the setting is for
    assert _surface_kinds(lone, lone_k, on, -1.0, 2.0)[-1] == 1
    pair = np.vstack([wx, c[None], (c + np.eye(dim)[0] * l0)[None]])
    pair_k = np.concatenate([wk, [FLUID, FLUID]])
    np.testing.assert_array_equal(_surface_kinds(pair, pair_k, base, -1.0, 2.0),
                                  _surface_kinds(pair, pair_k, on, -1.0, 2.0))
    corner = np.full(dim, mid - 2 * l0)  # a 5^d block centred over the slab, l0 above its top
    corner[-1] = l0
    blk = lattice(dim, 5) * l0 + corner
    bx = np.vstack([wx, blk])
    bk = np.concatenate([wk, np.full(len(blk), FLUID)])
    np.testing.assert_array_equal(_surface_kinds(bx, bk, base, -1.0, 2.0), _surface_kinds(bx, bk, on, -1.0, 2.0))
