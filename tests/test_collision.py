"""The dynamic particle collision (solver/collision.py, Jandaghian & Shakibaeinia 2020) against
the pair algebra it states: its coefficient at a given distance, restitution, the fluid's momentum on a random cloud; walls left to Koshizuka's model."""
import numpy as np
import pytest

from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID, WALL

from helpers import lattice

L0 = 0.1
RHO = 1000.0


def _du(x, v, kind, p, dim, **params):
    """du of one dynamic-collision pass from the state (x, v, p); nothing moves."""
    sp = SolverParams(dim=dim, l0=L0, collision_model="dynamic", nu=0.0, shifting=False, **params)
    sim = Simulation(x, kind, sp, [-1.0] * dim, [2.0] * dim, v=v)
    sim.rebuild_neighbours()
    n = len(x)
    pp = np.zeros(sim.state.capacity)
    pp[:n] = p
    sim.state.p.from_numpy(pp)
    col = sim.workers.collision
    col.compute()
    du = col.du.to_numpy()[:n].astype(np.float64)
    sim.release()
    return du


def _pair(dim, r, u_rel, kinds=(FLUID, FLUID), p=(0.0, 0.0)):
    """Two particles a distance r apart along the first axis; the first moves with u_rel."""
    x = np.zeros((2, dim)) + 0.5
    x[1, 0] += r
    v = np.zeros((2, dim))
    v[0] = u_rel
    return x, v, np.array(kinds), np.array(p)


def _koshizuka_pass(x, v, kind, dim, dt=1e-3, **params):
    """The velocities of x's particles after the step's collision pass (StepKernels.collision)."""
    sp = SolverParams(dim=dim, l0=L0, nu=0.0, shifting=False, **params)
    sim = Simulation(x, kind, sp, [-1.0] * dim, [2.0] * dim, v=v)
    sim.rebuild_neighbours()
    sim.kernels.collision(dt)
    out = sim.state.v.to_numpy()[:len(x)].astype(np.float64)
    sim.release()
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_head_on_pair_keeps_the_stated_share_of_its_approach(dim, precision):
    """Approaching pairs at 0.9, 0.7 and 0.4 l0 (far apart from each other): the normal
    relative velocity becomes (1 - k(1 + e)) u_n with k = sqrt(l0/r - 1) above l0/2 and 1
    below; the tangential part is untouched; the kinetic energy falls; the two changes of a
    pair are equal and opposite."""
    e = 0.2
    u = np.zeros(dim)
    u[0], u[-1] = 2.0, 0.5                               # approach along x, shear along the last axis
    ratios = (0.9, 0.7, 0.4)
    pairs = [_pair(dim, q * L0, u) for q in ratios]
    x = np.concatenate([pr[0] + [3 * L0 * m] + np.zeros(dim) for m, pr in enumerate(pairs)])
    v = np.concatenate([pr[1] for pr in pairs])
    du = _du(x, v, np.full(len(x), FLUID), np.zeros(len(x)), dim, restitution=e).reshape(3, 2, dim)
    v = v.reshape(3, 2, dim)
    tol = 1e-12 if precision == "f64" else 2e-6
    for q, d, vv in zip(ratios, du, v):
        k = 1.0 if q < 0.5 else np.sqrt(1.0 / q - 1.0)
        assert np.allclose(d[0] + d[1], 0.0, atol=tol)
        v_new = vv + d
        rel = v_new[0] - v_new[1]
        assert rel[0] == pytest.approx((1.0 - k * (1.0 + e)) * 2.0, rel=1e-5, abs=tol)
        assert rel[-1] == pytest.approx(0.5, abs=tol)
        assert (v_new ** 2).sum() < (vv ** 2).sum()


@pytest.mark.parametrize("dim", [2, 3])
def test_walls_are_left_to_the_fixed_distance_model(dim, f64):
    """With the dynamic model a fluid particle 0.6 l0 from a wall particle gets no DPC term;
    the step's Koshizuka pass (collision_ratio 0.8) handles the wall alone, as an immovable
    partner: the normal velocity becomes -e u_n; an approaching fluid pair is left alone there."""
    e, dt = 0.5, 1e-3
    u = np.zeros(dim)
    u[0] = 1.0
    wall = _pair(dim, 0.6 * L0, u, kinds=(FLUID, WALL))
    assert np.all(_du(*wall, dim, restitution=e) == 0.0)
    fluid = _pair(dim, 0.6 * L0, u)
    for (x, v, kind, _), expect in ((wall, -e), (fluid, 1.0)):
        v_new = _koshizuka_pass(x, v, kind, dim, dt, collision_model="dynamic", restitution=e)
        assert v_new[0][0] == pytest.approx(expect, rel=1e-12)
        assert np.all(v_new[1] == v[1])


@pytest.mark.parametrize("dim", [2, 3])
def test_random_cloud_conserves_momentum_and_leaves_a_resting_lattice(dim, precision):
    """A jittered, compressed cloud with random velocities and pressures: the pair terms sum
    to zero (total momentum to round-off) while many pairs are changed; a perfect lattice
    at rest with zero pressure gets nothing."""
    rng = np.random.default_rng(7)
    side = 8 if dim == 2 else 5
    lat = lattice(dim, side) * L0
    x = 0.3 + 0.85 * lat + rng.uniform(-0.15, 0.15, lat.shape) * L0
    v = rng.normal(0.0, 1.0, x.shape)
    p = rng.uniform(0.0, 4000.0, len(x))
    kind = np.full(len(x), FLUID)
    du = _du(x, v, kind, p, dim)
    assert np.count_nonzero(np.abs(du).sum(1)) > len(x) // 2
    tol = 1e-12 if precision == "f64" else 1e-5
    assert np.abs(du.sum(0)).max() < tol * np.abs(du).sum()
    rest = _du(0.3 + lat, np.zeros_like(lat), kind, np.zeros(len(lat)), dim)
    assert np.all(rest == 0.0)


def test_the_dynamic_pass_is_built_only_for_the_dynamic_model(f64):
    x, v, kind, p = _pair(2, 0.7 * L0, np.array([1.0, 0.0]))
    for model, has in (("dynamic", True), ("koshizuka", False)):
        sp = SolverParams(dim=2, l0=L0, collision_model=model, nu=0.0)
        sim = Simulation(x, kind, sp, [-1.0] * 2, [2.0] * 2, v=v)
        assert (sim.workers.collision is not None) == has
        sim.release()


def _wall_slider(dim, height, offset, sink=0.5):
    """Two layers of a flat wall lattice (spacing L0, top layer at z = 0.5, 9 sites a side)
    and one fluid particle ``height`` above it, ``offset`` (in L0) along the first axis from a
    wall site, sliding along x at 1 m/s and sinking at ``sink`` m/s."""
    side = np.arange(-4, 5) * L0 + 0.5
    axes = [side] * (dim - 1) + [np.array([0.5 - L0, 0.5])]
    walls = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    xf = np.full(dim, 0.5)
    xf[0] += offset * L0
    xf[-1] += height
    x = np.vstack([xf, walls])
    v = np.zeros_like(x)
    v[0, 0], v[0, -1] = 1.0, -sink
    kind = np.array([FLUID] + [WALL] * len(walls))
    return x, v, kind




@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("model", ["dynamic", "koshizuka"])
def test_wall_collision_acts_along_each_close_pair(dim, model, f64):
    """A particle 0.6 l0 above a flat wall lattice, a quarter site behind a wall site, sliding
    at 1 m/s: the pair form brakes it by the (1 + e) share of its approach to the site ahead
    (u_x 1 -> 0.82 at e = 0.2), whichever model the fluid pairs use.  1.2 l0 above the wall
    nothing happens."""
    e = 0.2
    kw = dict(collision_model=model, restitution=e)
    x, v, kind = _wall_slider(dim, 0.6 * L0, -0.25, sink=0.0)
    r = np.hypot(0.25, 0.6)
    pair = _koshizuka_pass(x, v, kind, dim, **kw)[0]
    assert pair[0] == pytest.approx(1.0 - (1.0 + e) * (0.25 / r) ** 2, rel=1e-9)
    far = _wall_slider(dim, 1.2 * L0, 0.25)
    assert np.array_equal(_koshizuka_pass(*far, dim, **kw)[0], far[1][0])
