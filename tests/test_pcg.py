"""The matrix-free PCG against numpy.linalg.solve of the explicitly assembled PPE."""
import numpy as np
import pytest

from taichi_mps.linalg.pcg import PCG
from taichi_mps.scene import geometry as builder
from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import DUMMY, FLUID, WALL
from taichi_mps.mps.weights import lattice_constants

from helpers import tank_2d, tank_3d


def weights(x, i, re, members):
    d = np.sqrt(((x[members] - x[i]) ** 2).sum(1))
    ok = (d > 0) & (d < re)
    return members[ok], re / d[ok] - 1


def assemble(x, kind, p, dt):
    """The PPE of pressure.py, assembled densely from first principles (no solver code)."""
    n = len(x)
    all_ = np.arange(n)
    re_nd, re_lap = p.re_nd, p.re_lap
    n0 = lattice_constants(p.dim, p.l0, re_nd).n0
    lc = lattice_constants(p.dim, p.l0, re_lap)
    nd = np.array([weights(x, i, re_nd, all_)[1].sum() for i in range(n)])
    solve_set = np.flatnonzero((kind == FLUID) | (kind == WALL))
    active = np.zeros(n, bool)
    active[solve_set] = nd[solve_set] >= p.beta * n0
    idx = np.flatnonzero(active)
    pos = {int(i): k for k, i in enumerate(idx)}
    A = np.zeros((len(idx), len(idx)))
    coef = 2 * p.dim / (lc.lam * lc.n0)
    for k, i in enumerate(idx):
        js, w = weights(x, i, re_lap, solve_set)
        A[k, k] = coef * w.sum()
        for j, wj in zip(js, w):
            if active[j]:
                A[k, pos[int(j)]] -= coef * wj
    return A, active, nd


@pytest.mark.parametrize("layout", ["backend", "gpu"])
@pytest.mark.parametrize("preconditioner", ["jacobi", "ssor", "twolevel"])
@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3D: slow (suite time)
def test_pcg_matches_dense_solve(dim, preconditioner, layout, f64):
    """Both loop layouts: the backend's (on the CPU the whole solve in one serial launch) and
    the GPU's (parallel loops, batches of unrolled iterations), run here on the CPU."""
    case = tank_2d(l0=0.05, source="pnd") if dim == 2 else tank_3d(l0=0.06, width=0.24, depth=0.24, source="pnd")
    x, kind, p, lo, hi = case
    rng = np.random.default_rng(4)
    x = x.copy()
    x[kind == FLUID] += rng.uniform(-0.1, 0.1, (int((kind == FLUID).sum()), dim)) * p.l0
    # the reference below marks the free surface by n* < beta n0 alone (the scan cone is
    # tested in test_surface.py)
    sim = Simulation(x, kind, p.with_(cg_tol=1e-13, preconditioner=preconditioner, surface_cone=False), lo, hi)
    assert sim.pcg.preconditioner == preconditioner
    if layout == "gpu":
        sim.pcg = PCG(sim.state.capacity, batch=sim.pcg.batch, preconditioner=sim.pcg.pre, gpu_layout=True)
        assert not sim.pcg.one_launch
    else:
        assert sim.pcg.one_launch
    dt = 1e-3
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(dt)
    assert sim.ppe.anchor() == 0
    sim.ppe.source(dt, "pnd", False, p.gamma)
    info = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, 1e-13, 5000)
    assert info.converged

    A, active, nd = assemble(x, kind, p, dt)
    assert np.allclose(sim.state.n.to_numpy(), nd, rtol=1e-12, atol=1e-12)
    assert np.array_equal(sim.ppe.active.to_numpy().astype(bool), active)
    assert 0 < active.sum() < (kind != 2).sum()  # a real free surface exists
    n0 = lattice_constants(dim, p.l0, p.re_nd).n0
    b = p.gamma * p.rho / dt**2 * (nd - n0) / n0  # -(pnd source), the rhs of A p = -lap p
    rhs = sim.ppe.rhs.to_numpy()
    assert np.allclose(rhs[active], b[active], rtol=1e-12, atol=1e-9 * np.abs(b).max())
    assert np.all(rhs[~active] == 0)
    p_ref = np.linalg.solve(A, rhs[active])
    got = sim.state.p.to_numpy()
    err = np.abs(got[active] - p_ref).max() / np.abs(p_ref).max()
    assert err < 1e-8, err
    assert np.all(got[~active] == 0)
    # warm start from the solution converges at once
    again = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, 1e-8, 5000)
    assert again.iterations <= 1


def test_closed_box_without_free_surface_is_anchored(f64):
    l0 = 0.05
    fluid = builder.fluid_box([0, 0], [0.3, 0.3], l0)
    walls = builder.tank([0, 0], [0.3, 0.3], l0, open_top=False)
    x, kind = builder.combine(fluid, walls)
    p = SolverParams(dim=2, l0=l0, source="pnd")
    sim = Simulation(x, kind, p, [-0.3, -0.3], [0.6, 0.6])
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(1e-3)
    assert sim.ppe.surface.to_numpy()[kind != 2].sum() == 0  # no Dirichlet row at all
    assert sim.ppe.anchor() == 1                              # one cluster, one pin
    info = sim.step(1e-3)
    assert info.solve.converged and info.pinned == 1
    assert np.all(np.isfinite(sim.state.p.to_numpy()))


def test_two_pockets_get_one_pin_each(f64):
    l0 = 0.05
    parts = []
    for x0 in (0.0, 1.0):  # two closed boxes far apart
        parts.append(builder.fluid_box([x0, 0], [x0 + 0.2, 0.2], l0))
        parts.append(builder.tank([x0, 0], [x0 + 0.2, 0.2], l0, open_top=False))
    x, kind = builder.combine(*parts)
    sim = Simulation(x, kind, SolverParams(dim=2, l0=l0), [-0.5, -0.5], [1.7, 0.7])
    info = sim.step(1e-3)
    assert info.pinned == 2 and info.solve.converged


def _iterations(p, x, kind, lo, hi, preconditioners, **sim_kw):
    its = {}
    for pre in preconditioners:
        sim = Simulation(x, kind, p.with_(preconditioner=pre), lo, hi, **sim_kw)
        sim.rebuild_neighbours()
        sim.kernels.number_density()
        sim.ppe.mark_rows(1e-3)
        sim.ppe.anchor()
        sim.ppe.source(1e-3, "pnd", False, 0.2)
        sim.state.p.fill(0)
        info = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, 1e-10, 5000)
        assert info.converged
        its[pre] = info.iterations
        sim.release()
    return its


def test_ssor_needs_fewer_iterations_than_jacobi(f64):
    """Same system, same tolerance: SSOR (omega 1.7) needs fewer iterations than Jacobi."""
    its = _iterations(*_tank(), ("jacobi", "ssor"))
    assert its["ssor"] < 0.8 * its["jacobi"], its  # 34 vs 50 measured; the gap grows with N


def _tank(l0=0.025):
    x, kind, p, lo, hi = tank_2d(l0=l0, width=0.5, depth=0.5, source="pnd")
    return p, x, kind, lo, hi


def jacobi_pcg_iterations(A, b, tol):
    """Iterations of textbook Jacobi-PCG from x = 0 to |r| <= tol |b| (numpy reference)."""
    d = np.diag(A)
    x = np.zeros_like(b)
    r = b.copy()
    z = r / d
    s = z.copy()
    rz = r @ z
    it = 0
    while r @ r > tol * tol * (b @ b):
        q = A @ s
        alpha = rz / (s @ q)
        x += alpha * s
        r -= alpha * q
        z = r / d
        rz, rz_old = r @ z, rz
        s = z + rz / rz_old * s
        it += 1
    return it


@pytest.mark.slow  # long: run with -m slow (the default suite's time on 2 cores)
def test_twolevel_iterations_do_not_grow_with_resolution(f64):
    """The coarse correction removes the smooth modes: at half the spacing (4x the
    unknowns) Jacobi's iterations (numpy, on the densely assembled PPE) grow ~1.5-2x; the
    two-level ones barely move."""
    its = {}
    for l0 in (0.025, 0.0125):
        p, x, kind, lo, hi = _tank(l0)
        A, active, nd = assemble(x, kind, p, 1e-3)
        n0 = lattice_constants(2, p.l0, p.re_nd).n0
        b = 0.2 * p.rho / 1e-3 ** 2 * (nd - n0) / n0
        its[l0] = (jacobi_pcg_iterations(A, b[active], 1e-10),
                   _iterations(p, x, kind, lo, hi, ("twolevel",))["twolevel"])
    (j1, t1), (j2, t2) = its[0.025], its[0.0125]
    assert j2 > 1.4 * j1, its
    assert t2 < 1.15 * t1, its
    assert t2 < 0.5 * j2, its


def test_twolevel_grows_its_band_storage(f64):
    """A band too small for the system is detected before the solve and grown."""
    p, x, kind, lo, hi = _tank()
    sim = Simulation(x, kind, p.with_(preconditioner="twolevel"), lo, hi)
    sim._make_solver(band_entries=8)
    small = sim.coarse
    info = sim.step(1e-3)
    assert info.solve.converged
    assert sim.coarse is not small and sim.coarse.band_entries > 8
    assert sim.coarse.nc[None] > 1 and sim.coarse.bw[None] >= 1


def _coarse_matrix(sim):
    """E = L L^T from the two-level band after a solve (its Cholesky factor)."""
    c = sim.coarse
    n, bw = int(c.nc[None]), int(c.bw[None])
    band = c.band.to_numpy()[: n * (bw + 1)].reshape(n, bw + 1)
    L = np.zeros((n, n))
    for r in range(n):
        for col in range(max(0, r - bw), r + 1):
            L[r, col] = band[r, col - r + bw]
    return L @ L.T


@pytest.mark.parametrize("boxes", [1, 2], ids=["closed_box", "two_pockets"])
def test_twolevel_on_pinned_systems(boxes, f64):
    """Issue 16, defect 10: after pinning, the coarse matrix is Z^T A Z of the rows as they
    are (no stale entry of the pinned row), and the solve matches a dense one."""
    l0 = 0.05
    parts = []
    for x0 in [0.0, 1.0][:boxes]:
        parts.append(builder.fluid_box([x0, 0], [x0 + 0.3, 0.3], l0))
        parts.append(builder.tank([x0, 0], [x0 + 0.3, 0.3], l0, open_top=False))
    x, kind = builder.combine(*parts)
    p = SolverParams(dim=2, l0=l0, source="pnd", preconditioner="twolevel", cg_tol=1e-13)
    sim = Simulation(x, kind, p, [-0.3, -0.3], [1.6, 0.6])
    dt = 1e-3
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(dt)
    assert sim.ppe.anchor() == boxes
    sim.ppe.source(dt, "pnd", False, p.gamma)
    info = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, 1e-13, 5000)
    assert info.converged
    A_full, active_full, _ = assemble(x, kind, p, dt)
    active = sim.ppe.active.to_numpy().astype(bool)
    pinned = np.flatnonzero(active_full & ~active)
    assert len(pinned) == boxes
    keep = [k for k, i in enumerate(np.flatnonzero(active_full)) if active[i]]
    A = A_full[np.ix_(keep, keep)]
    rows = np.flatnonzero(active)
    cell_of = sim.grid.cell_of.to_numpy()
    cmap = sim.coarse.cmap.to_numpy()
    Z = np.zeros((len(rows), int(sim.coarse.nc[None])))
    Z[np.arange(len(rows)), cmap[cell_of[rows]]] = 1.0
    E = Z.T @ A @ Z
    assert np.allclose(_coarse_matrix(sim), E, rtol=1e-10, atol=1e-10 * np.abs(E).max())
    rhs = sim.ppe.rhs.to_numpy()
    ref = np.linalg.solve(A, rhs[rows])
    got = sim.state.p.to_numpy()[rows]
    assert np.abs(got - ref).max() <= 1e-8 * np.abs(ref).max()


def test_convergence_is_declared_on_the_true_residual(precision):
    """Issue 16, defect 10: the reported residual is |b - A x| / |b| recomputed after the
    solve, and 'converged' means it meets the tolerance (in f32 the recursive one drifts)."""
    x, kind, p, lo, hi = tank_2d(l0=0.02, source="pnd")
    sim = Simulation(x, kind, p.with_(preconditioner="jacobi"), lo, hi)
    dt = 1e-3
    sim.step(dt)
    # the system of the positions the step ended at (the step's own PPE was built before
    # its correction and shifting moved the particles), compared with assemble() below
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(dt)
    sim.ppe.anchor()
    sim.ppe.source(dt, "pnd", False, p.gamma)
    tol = 1e-5 if precision == "f32" else 1e-10
    sim.state.p.fill(0)
    info = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, tol, 5000)
    A, active, _ = assemble(sim.state.x.to_numpy().astype(np.float64), kind, p, dt)
    b = sim.ppe.rhs.to_numpy().astype(np.float64)[active]
    xs = sim.state.p.to_numpy().astype(np.float64)[active]
    if np.array_equal(sim.ppe.active.to_numpy().astype(bool), active):
        true = np.linalg.norm(b - A @ xs) / np.linalg.norm(b)
        assert info.residual == pytest.approx(true, rel=0.05, abs=tol * 0.05)
    assert info.converged and info.residual <= tol


@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_surface_values_enter_the_solve(dim, f64):
    """numerics.surface_pressure = "hydrostatic": a flat surface's top particle, away from the
    sides, holds rho |g| l0/2 (its outward normal is vertical); a side face's particle holds 0;
    and the solve with these Dirichlet values and no source is the dense solve of
    A p = c sum_{j Dirichlet} w_ij p_j (the values moved to the right-hand side)."""
    if dim == 2:
        x, kind, p, lo, hi = tank_2d(l0=0.05, width=0.5, depth=0.3, surface_pressure="hydrostatic")
    else:
        x, kind, p, lo, hi = tank_3d(l0=0.06, width=0.48, depth=0.24, surface_pressure="hydrostatic")
    p = p.with_(cg_tol=1e-13, preconditioner="jacobi", surface_cone=False)
    sim = Simulation(x, kind, p, lo, hi)
    dt = 1e-3
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    sim.ppe.mark_rows(dt)
    sim.ppe.source(dt, "divergence", False, 0.0)   # at rest: no source, only the surface values
    info = sim.pcg.solve(sim.ppe, sim.state.p, sim.ppe.rhs, 1e-13, 5000)
    assert info.converged
    sim.ppe.set_dirichlet(sim.state.p)
    got = sim.state.p.to_numpy()[:len(x)]
    ps = sim.ppe.p_surface.to_numpy()[:len(x)]
    surface = sim.ppe.surface.to_numpy()[:len(x)].astype(bool)
    sim.release()

    fluid = kind == FLUID
    top = fluid & np.isclose(x[:, -1], x[fluid, -1].max())
    span = x[fluid, :-1]
    away = top & np.all((x[:, :-1] > span.min(0) + 2.5 * p.l0) & (x[:, :-1] < span.max(0) - 2.5 * p.l0), axis=1)
    assert away.sum() > 0 and surface[top].all()
    np.testing.assert_allclose(ps[away], p.rho * 9.81 * p.l0 / 2, rtol=1e-12)
    assert np.all(ps[~surface] == 0) and np.all(ps[kind != FLUID] == 0)

    A, active, _nd = assemble(x, kind, p, dt)
    assert np.array_equal(~surface & ((kind == FLUID) | (kind == WALL)), active)
    solve_set = np.flatnonzero((kind == FLUID) | (kind == WALL))
    lap = lattice_constants(p.dim, p.l0, p.re_lap)
    coef = 2 * p.dim / (lap.lam * lap.n0)
    rhs = np.array([coef * sum(w * ps[j] for j, w in zip(*weights(x, i, p.re_lap, solve_set)) if not active[j])
                    for i in np.flatnonzero(active)])
    p_ref = np.linalg.solve(A, rhs)
    assert np.abs(got[active] - p_ref).max() < 1e-8 * np.abs(p_ref).max()
    np.testing.assert_array_equal(got[surface & fluid], ps[surface & fluid])


@pytest.mark.parametrize("dim", [2, 3])
def test_extrapolated_surface_value_follows_the_last_pressure_gradient(dim, f64):
    """numerics.surface_pressure = "extrapolated": a flat surface's top particle holds
    -n . grad p l0/2 of the pressure it carries from the last step (Euler: grad p = rho (g - a)),
    at most the hydrostatic rho |g| l0/2.  With a linear field of slope s rho |g| (the corrected
    gradient differentiates it exactly) the value is min(s, 1) rho |g| l0/2: half the still value
    under a surface accelerating down at g/2, the still value at rest and under a stiffer field,
    0 in free fall (p = 0)."""
    kw = dict(surface_pressure="extrapolated", guard=1e-3, force_support=0.4, surface_cone=False)
    if dim == 2:
        x, kind, p, lo, hi = tank_2d(l0=0.05, width=0.5, depth=0.3, **kw)
    else:
        x, kind, p, lo, hi = tank_3d(l0=0.06, width=0.48, depth=0.24, **kw)
    sim = Simulation(x, kind, p, lo, hi)
    fluid = kind == FLUID
    z_top = x[fluid, -1].max()
    top = fluid & np.isclose(x[:, -1], z_top)
    span = x[fluid, :-1]
    # away from the sides, whose corrected gradients see the side walls' pressures too
    away = top & np.all((x[:, :-1] > span.min(0) + 2.5 * p.l0) & (x[:, :-1] < span.max(0) - 2.5 * p.l0), axis=1)
    assert away.sum() > 0
    still = p.rho * 9.81 * p.l0 / 2
    got = {}
    n = len(x)
    try:
        for s in (0.0, 0.5, 1.0, 2.0):
            st = sim.state_dict()
            pressure = np.zeros(len(st["p"]))
            pressure[:n] = np.where(kind != DUMMY, s * p.rho * 9.81 * (z_top - x[:, -1]), 0.0)
            st["p"] = pressure
            sim.load_state_dict(st)
            sim.rebuild_neighbours()
            sim.kernels.number_density()
            sim.ppe.mark_rows(1e-3)
            got[s] = sim.ppe.p_surface.to_numpy()[:n]
            assert sim.ppe.surface.to_numpy()[:n][top].all()
    finally:
        sim.release()
    for s, ps in got.items():
        np.testing.assert_allclose(ps[away], min(s, 1.0) * still, rtol=1e-9, atol=1e-9 * still)
        assert np.all(ps >= 0) and np.all(ps <= still * (1 + 1e-12))


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_store_holds_the_assembled_matrix(dim, f64):
    """The PPE's pair store (row starts, columns, weights) is the off-diagonal part of the
    matrix assembled from first principles: the unknown pairs within re_lap, no other."""
    case = tank_2d(l0=0.05, source="pnd") if dim == 2 else tank_3d(l0=0.06, width=0.24, depth=0.24, source="pnd")
    x, kind, p, lo, hi = case
    rng = np.random.default_rng(9)
    x = x.copy()
    x[kind == FLUID] += rng.uniform(-0.1, 0.1, (int((kind == FLUID).sum()), dim)) * p.l0
    sim = Simulation(x, kind, p.with_(surface_cone=False), lo, hi)
    sim.rebuild_neighbours()
    sim.kernels.number_density()
    need = sim.ppe.mark_rows(1e-3)
    A, active, _ = assemble(x, kind, p, 1e-3)
    idx = np.flatnonzero(active)
    ppe = sim.ppe
    start, col, w = ppe.pstart.to_numpy(), ppe.pcol.to_numpy(), ppe.w_pair.to_numpy()
    assert need == start[-1] == np.count_nonzero(A - np.diag(np.diag(A)))
    got = np.zeros_like(A)
    pos = {int(i): k for k, i in enumerate(idx)}
    for k, i in enumerate(idx):
        cols = col[start[i]:start[i + 1]]
        assert len(set(cols.tolist())) == len(cols)
        for j, wj in zip(cols, w[start[i]:start[i + 1]]):
            got[k, pos[int(j)]] = -ppe.lap_coef * wj
    assert np.allclose(got, A - np.diag(np.diag(A)), rtol=1e-12, atol=0)
    assert np.all(np.diff(start)[~active] == 0)


def test_pair_store_grows_when_short(f64, monkeypatch):
    """A pair store too small for the rows is grown in the step (with a warning), and the
    step is the one a large enough store gives, bit for bit."""
    from taichi_mps.solver import memory

    p, x, kind, lo, hi = _tank()
    ref = Simulation(x, kind, p, lo, hi)
    monkeypatch.setattr(memory, "pair_entries", lambda *a: 16)
    sim = Simulation(x, kind, p, lo, hi)
    assert sim.ppe.max_pairs == 16
    with pytest.warns(UserWarning, match="PPE pair store grown"):
        info = sim.step(1e-3)
    assert info.solve.converged and sim.ppe.max_pairs > 16
    ref.step(1e-3)
    a, b = ref.to_numpy(), sim.to_numpy()
    for key in ("x", "v", "p"):
        assert np.array_equal(a[key], b[key]), key


@pytest.mark.parametrize("dim", [2, 3])
def test_serial_and_parallel_loops_give_the_same_steps(dim, f64, monkeypatch):
    """Below backend.SERIAL_BELOW particles every loop runs serially on the CPU; the parallel
    loops the larger systems (and the GPU) run give the same states bit for bit."""
    from taichi_mps import backend

    case = tank_2d(l0=0.05) if dim == 2 else tank_3d(l0=0.06, width=0.24, depth=0.24)
    x, kind, p, lo, hi = case
    rng = np.random.default_rng(2)
    x = x.copy()
    x[kind == FLUID] += rng.uniform(-0.05, 0.05, (int((kind == FLUID).sum()), dim)) * p.l0
    states = []
    for below in (10**9, 0):
        monkeypatch.setattr(backend, "SERIAL_BELOW", below)
        sim = Simulation(x, kind, p, lo, hi)
        assert sim.ppe.serial_small == (below > 0) and sim.nlist.serial_small == (below > 0)
        for _ in range(5):
            sim.step(1e-3)
        states.append(sim.to_numpy())
        sim.release()
    for key in ("x", "v", "p", "n"):
        assert np.array_equal(states[0][key], states[1][key]), key
