"""Free-surface detection: the number-density criterion n* < beta n0, the moment-matrix
(shape) criterion numerics.surface_eigen and the scan cone numerics.surface_cone, on lattice
blocks with known surfaces."""
import numpy as np
import pytest

from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID


def _flags(dim, scale, surface_eigen, l0=0.1, cone=False, hole=False, jitter=0.0, seed=0):
    """Surface flags of a cubic lattice block (spacing scale*l0) by depth below its faces;
    ``hole`` removes the centre particle, ``jitter`` moves every particle by up to that many
    l0 per axis (uniform)."""
    side = 9 if dim == 2 else 7
    idx = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)
    if hole:
        idx = idx[~np.all(idx == side // 2, axis=1)]
    x = idx * l0 * scale + np.random.default_rng(seed).uniform(-jitter, jitter, idx.shape) * l0
    s = _surface(x, SolverParams(dim=dim, l0=l0, surface_eigen=surface_eigen, surface_cone=cone), -1.0, 2.0)
    depth = np.minimum(idx, side - 1 - idx).min(1)
    return s, depth


def _surface(x, p, lo, hi):
    """The PPE's free-surface flags of fluid particles at ``x`` (domain [lo, hi] per axis)."""
    sim = Simulation(x, np.full(len(x), FLUID), p, [lo] * p.dim, [hi] * p.dim)
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(1e-3)
    s = sim.ppe.surface.to_numpy()[:len(x)]
    sim.release()
    return s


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
