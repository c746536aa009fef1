"""Neighbour search against brute force, removal of escapees, the prefix sum."""
import numpy as np
import pytest
import taichi as ti

from taichi_mps.scene import geometry as builder
from taichi_mps.search.grid import NeighbourGrid
from taichi_mps.solver.params import SolverParams
from taichi_mps.state import DUMMY, FLUID, M_ALL, M_FLUID, REMOVED, WALL, ParticleState

K = 160  # room for every neighbour in these tests


@ti.data_oriented
class Collector:
    """Writes each particle's neighbour ids (as the grid visits them) into a field."""

    def __init__(self, grid, nb=None):
        self.grid = grid
        self.nb = nb or grid
        self.ids = ti.field(ti.i32, shape=(grid.capacity, K))
        self.cnt = ti.field(ti.i32, shape=grid.capacity)

    @ti.kernel
    def collect(self, re: float, mask: ti.template()):
        for i in range(self.grid.capacity):
            n = 0
            if self.grid.state.kind[i] != REMOVED:
                acc = ti.Struct(n=0)
                self.nb.for_each_neighbour(i, self.grid.state.x[i], re, mask,
                                           ti.static(self._body_for(self)), acc)
                n = acc.n
            self.cnt[i] = n

    def _body_for(self, buf):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            buf.ids[i, acc.n] = j
            acc.n += 1
        return body

    def lists(self):
        ids, cnt = self.ids.to_numpy(), self.cnt.to_numpy()
        return [sorted(ids[i, : cnt[i]].tolist()) for i in range(len(cnt))]


def brute(x, kind, re, mask):
    out = []
    for i in range(len(x)):
        if kind[i] == REMOVED:
            out.append([])
            continue
        d2 = ((x - x[i]) ** 2).sum(1)
        ok = (d2 < re * re) & (d2 > 0) & (kind != REMOVED) & (((mask >> np.clip(kind, 0, 31)) & 1) == 1)
        out.append(sorted(np.flatnonzero(ok).tolist()))
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbours_match_brute_force(dim, precision):
    rng = np.random.default_rng(7 + dim)
    n = 900 if dim == 2 else 2500
    lo, hi = np.zeros(dim), np.ones(dim)
    x = rng.uniform(lo, hi, (n, dim))
    # crowd the faces and corners of the box, where cell indices are easiest to get wrong
    x[:100] = np.where(rng.random((100, dim)) < 0.5, lo + 1e-7, hi - 1e-7) * (rng.random((100, dim)) < 0.7) \
        + x[:100] * (rng.random((100, dim)) >= 0.7)
    x[:100] = np.clip(x[:100], lo, hi - 1e-7)
    kind = rng.choice([FLUID, WALL, DUMMY], n).astype(np.int32)
    kind[100:130] = REMOVED
    state = ParticleState(n + 10, dim)  # spare capacity stays REMOVED
    state.load(x, kind)
    re = 0.13 if dim == 2 else 0.16
    grid = NeighbourGrid(state, lo, hi, re)
    assert grid.build() == 0
    col = Collector(grid)
    xs = state.x.to_numpy().astype(np.float64)  # positions as stored (f32 or f64)
    ks = state.kind.to_numpy()
    for mask in (M_ALL, M_FLUID):
        col.collect(re, mask)
        got = col.lists()
        want = brute(xs, ks, re, mask)
        # pairs at distance ~re can flip under f32 rounding; compare away from that shell
        for i in range(n):
            if got[i] != want[i]:
                diff = set(got[i]) ^ set(want[i])
                r = np.sqrt(((xs[list(diff)] - xs[i]) ** 2).sum(1))
                assert np.allclose(r, re, rtol=1e-5), (i, sorted(diff), r)
        assert sum(map(len, got)) > 3 * n  # the test really exercises neighbourhoods


def test_escapees_are_removed_and_counted(f64):
    x = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, -0.01], [np.nan, 0.5], [0.2, 0.999], [1e30, 0]])
    state = ParticleState(6, 2)
    state.load(x, np.zeros(6, np.int32))
    grid = NeighbourGrid(state, [0, 0], [1, 1], 0.1)
    assert grid.build() == 4
    kind = state.kind.to_numpy()
    assert kind.tolist() == [FLUID, REMOVED, REMOVED, REMOVED, FLUID, REMOVED]
    assert grid.removed_total[None] == 4
    assert grid.build() == 0  # counted once


def test_prefix_sum_over_many_blocks(f64):
    # more cells than one scan block (256): the two-level scan must stitch blocks together
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (5000, 2))
    state = ParticleState(5000, 2)
    state.load(x, np.zeros(5000, np.int32))
    grid = NeighbourGrid(state, [0, 0], [1, 1], 1 / 40)
    grid.build()
    nc = grid.ncell_total[None]
    assert nc == 1600
    start = grid.cell_start.to_numpy()[: nc + 1]
    ci = np.floor(x * 40).astype(int)
    counts = np.bincount(ci[:, 0] + 40 * ci[:, 1], minlength=nc)
    assert np.array_equal(start, np.concatenate([[0], np.cumsum(counts)]))
    ids = grid.sorted_ids.to_numpy()
    for c in (0, 255, 256, 257, 1000, 1599):
        members = ids[start[c]:start[c + 1]]
        assert sorted(members) == members.tolist()  # sorted within the cell: fixed sum order
        assert set(members) == set(np.flatnonzero(ci[:, 0] + 40 * ci[:, 1] == c))


def random_cloud(seed, n, dim, lo, hi, cell):
    """n particles of random kinds uniform in [lo, hi)^dim, and a grid built over them."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(lo, hi, (n, dim))
    kind = rng.choice([FLUID, WALL, DUMMY], n).astype(np.int32)
    state = ParticleState(n, dim)
    state.load(x, kind)
    grid = NeighbourGrid(state, np.zeros(dim), np.ones(dim), cell)
    grid.build()
    return rng, x, kind, state, grid


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbour_list_matches_brute_force(dim, f64):
    from taichi_mps.search.nlist import NeighbourList

    n = 700
    re = 0.15 if dim == 2 else 0.2
    rng, x, kind, state, grid = random_cloud(21, n, dim, 0.0, 1.0, re)
    small = NeighbourList(state, grid, re, 10)
    need = small.build()
    assert need > 10  # too small: reports what it needs and fills nothing
    nl = NeighbourList(state, grid, re, need)
    assert nl.build() == need
    col = Collector(grid, nl)
    for mask in (M_ALL, M_FLUID):
        col.collect(re, mask)
        assert col.lists() == brute(x, kind, re, mask)
        col.collect(0.6 * re, mask)  # a smaller radius filters the list
        assert col.lists() == brute(x, kind, 0.6 * re, mask)


@pytest.mark.parametrize("dim", [2, 3])
def test_inner_section_serves_the_smaller_radii_exactly(dim, f64):
    from taichi_mps.search.nlist import NeighbourList

    n = 700
    re = 0.15 if dim == 2 else 0.2
    inner = 0.6 * re
    rng, x, kind, state, grid = random_cloud(22, n, dim, 0.0, 1.0, re)
    short = NeighbourList(state, grid, re, 200 * n, inner, inner, 10)
    short.build()
    assert short.inner_needed > 10  # its section too small: it says what it needs
    nl = NeighbourList(state, grid, re, 200 * n, inner, inner, short.inner_needed)
    nl.build()
    assert nl.inner_needed == short.inner_needed
    col = Collector(grid, nl)
    for r in (re, inner, 0.5 * re, 0.61 * re):   # 0.61 re: past the inner radius, the whole list
        for mask in (M_ALL, M_FLUID):
            col.collect(r, mask)
            assert col.lists() == brute(x, kind, r, mask), (r, mask)
    # the inner section holds exactly the pairs within its reach
    ic, nbr = nl.icount.to_numpy(), nl.nbr.to_numpy()
    base = nl.capacity * nl.width
    rows = [sorted(nbr[base + i * nl.iwidth: base + i * nl.iwidth + ic[i]].tolist()) for i in range(n)]
    assert rows == brute(x, kind, inner, M_ALL)


@pytest.mark.parametrize("dim", [2, 3])
def test_verlet_list_stays_exact_while_moves_are_under_half_the_skin(dim, f64):
    from taichi_mps.search.nlist import NeighbourList

    n = 600
    re, skin = 0.12, 0.04
    rng, x, kind, state, grid = random_cloud(5, n, dim, 0.1, 0.9, re + skin)
    nl = NeighbourList(state, grid, re + skin, 200 * n)
    nl.build()
    assert nl.max_move() == 0.0
    # every particle moves just under skin/2 in a random direction
    d = rng.normal(size=(n, dim))
    d *= 0.499 * skin / np.linalg.norm(d, axis=1, keepdims=True)
    moved = x + d
    state.x.from_numpy(moved)
    assert 0.49 * skin < nl.max_move() < 0.5 * skin
    col = Collector(grid, nl)
    for mask in (M_ALL, M_FLUID):
        col.collect(re, mask)
        assert col.lists() == brute(moved, kind, re, mask)
    # a non-finite position asks for a rebuild
    bad = moved.copy()
    bad[7] = np.nan
    state.x.from_numpy(bad)
    assert not nl.max_move() < 1.0


def test_verlet_skin_changes_nothing_but_round_off(f64):
    """A dam break run with the skin (list rebuilt now and then) and without (every step)
    gives the same particles to round-off: the skin is a saving, not an approximation."""
    from helpers import make_sim

    fluid = builder.fluid_box([0.0, 0.0], [0.2, 0.4], 0.02)
    walls = builder.tank([0.0, 0.0], [0.8, 0.5], 0.02)
    x, kind = builder.combine(fluid, walls)
    out = {}
    for skin in (0.0, 0.3):
        p = SolverParams(dim=2, l0=0.02, dt=1e-3, skin_ratio=skin)
        sim = make_sim((x, kind, p, [-0.2, -0.2], [1.0, 0.8]))
        for _ in range(60):
            sim.step()
        out[skin] = (sim.state.x.to_numpy(), sim.list_builds, sim.steps)
    (x0, builds0, steps), (x1, builds1, _) = out[0.0], out[0.3]
    assert builds0 == 2 * steps + 1           # two per step, and one at the start
    assert builds1 < 0.5 * builds0, builds1    # the skin skips most of them
    assert np.abs(x0 - x1).max() < 1e-9 * 0.02


def test_simulation_grows_an_undersized_list(f64):
    import warnings

    from helpers import make_sim, tank_2d

    case = tank_2d(l0=0.05, dt=1e-3)
    ref, sim = make_sim(case), make_sim(case)
    sim._make_workers(50, 50)  # far too small, the whole list and its inner section
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sim.step()
    assert any("neighbour list grown" in str(m.message) for m in w)
    assert sim.nlist.max_entries > 50 and sim.nlist.max_inner > 50
    ref.step()
    assert np.array_equal(sim.state.x.to_numpy(), ref.state.x.to_numpy())
