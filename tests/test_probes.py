"""Probes against hand-built snapshots with known answers."""
import numpy as np
import pytest

from helpers import lattice
from taichi_mps.scene.schema import Probe as ProbeCfg
from taichi_mps.scene.probes import Probe, plan_kernel
from taichi_mps.state import FLUID, WALL


def _column_with_droplet(l0):
    # a 2D water column 10 particles high at x = 0, a droplet 5 l0 above it, a wall far away
    z = (np.arange(10) + 0.5) * l0
    x = np.stack([np.zeros(10), z], 1)
    drop = np.array([[0.2 * l0, z[-1] + 5 * l0]])
    wall = np.array([[5.0, -0.5 * l0]])
    pts = np.vstack([x, drop, wall])
    kind = np.array([FLUID] * 11 + [WALL], np.int32)
    return {"x": pts, "kind": kind, "v": np.zeros_like(pts), "p": np.zeros(len(pts)), "n": np.zeros(len(pts))}


@pytest.mark.parametrize("level, expected", [("contiguous", 10.0), ("highest", 15.0)])
def test_water_level_contiguous_ignores_spray(level, expected):
    l0 = 0.01
    snap = _column_with_droplet(l0)
    cfg = ProbeCfg(name="H", kind="water_level", x=[0.0], level=level)
    probe = Probe(cfg, l0, 2, 1000.0, snap["x"], snap["kind"], re_nd=2.1, beta=0.97)
    assert probe(snap) == pytest.approx(expected * l0, rel=1e-12)


def test_water_level_dry_gauge_reads_zero():
    l0 = 0.01
    snap = _column_with_droplet(l0)
    probe = Probe(ProbeCfg(name="H", kind="water_level", x=[1.0]), l0, 2, 1000.0, snap["x"], snap["kind"], re_nd=2.1, beta=0.97)
    assert probe(snap) == 0.0


@pytest.mark.parametrize("re_nd, expected", [(2.1, 1000.0), (3.1, None)])
def test_kernel_pressure_probe_radius_is_re_nd(re_nd, expected):
    """The kernel pressure probe averages within re_nd l0, the scene's radius (it was a
    fixed 2.1 l0): a particle at 2.5 l0 counts only with the larger radius."""
    l0 = 0.01
    pts = np.array([[l0, 0.0], [2.5 * l0, 0.0]])
    kind = np.array([FLUID, FLUID], np.int32)
    snap = {"x": pts, "kind": kind, "v": np.zeros_like(pts), "p": np.array([1000.0, 4000.0]), "n": np.zeros(2)}
    cfg = ProbeCfg(name="p", kind="pressure", position=[0.0, 0.0], method="kernel")
    got = Probe(cfg, l0, 2, 1000.0, pts, kind, re_nd=re_nd, beta=0.97)(snap)
    if expected is None:
        w1, w2 = 3.1 / 1 - 1, 3.1 / 2.5 - 1
        expected = (w1 * 1000 + w2 * 4000) / (w1 + w2)
    assert got == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("body, expected", [("leading", 12.0), ("connected", 5.0)])
def test_front_of_the_connected_body_ignores_a_droplet_ahead(body, expected):
    """A surge 5 particles long on the bed and a droplet 7 l0 ahead of it: the leading
    particle is the droplet, the connected body's front is the surge's."""
    l0 = 0.01
    surge = np.array([[(i + 0.5) * l0, (j + 0.5) * l0] for i in range(5) for j in range(3)])
    pts = np.vstack([surge, [[11.5 * l0, 0.5 * l0]], [[-0.5 * l0, -0.5 * l0]]])
    kind = np.array([FLUID] * 16 + [WALL], np.int32)
    snap = {"x": pts, "kind": kind, "v": np.zeros_like(pts), "p": np.zeros(len(pts)), "n": np.zeros(len(pts))}
    cfg = ProbeCfg(name="f", kind="front", wall=0.0, body=body)
    assert Probe(cfg, l0, 2, 1000.0, pts, kind, re_nd=2.1, beta=0.97)(snap) == pytest.approx(expected * l0)


@pytest.mark.parametrize("dim", [2, 3])
def test_pairs_and_bodies_against_brute_force(dim):
    from taichi_mps.scene.bodies import labels, pairs_within

    rng = np.random.default_rng(dim)
    x = rng.random((400, dim)) * np.array([1.0, 0.6, 0.8][:dim])
    r = 0.09 if dim == 2 else 0.16
    i, j = pairs_within(x, r)
    d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))
    bi, bj = np.nonzero(np.triu(d < r, 1))
    assert sorted(zip(i.tolist(), j.tolist())) == sorted(zip(bi.tolist(), bj.tolist()))
    # components by repeated boolean matrix closure
    adj = (d < r)
    reach = adj.copy()
    while True:
        nxt = reach | ((reach.astype(np.int32) @ adj.astype(np.int32)) > 0)
        if (nxt == reach).all():
            break
        reach = nxt
    lab = labels(x, r)
    assert (lab == np.argmax(reach, axis=1)).all()


def test_every_probe_kind_has_one_registered_measure():
    from taichi_mps.scene import probes

    assert set(probes.PROBE_KINDS) == set(probes._KINDS) and len(probes.PROBE_KINDS) == 10


@pytest.mark.parametrize("dim", [2, 3])
def test_pressure_sensor_area_average(dim):
    """A sensor on a wall face reads a uniform pressure exactly, the face-centre value of a
    linear (hydrostatic) field to 0.1% (its face is symmetric about the centre), the wet
    fraction of its face times the pressure when half of it is dry, and 0 when dry."""
    from taichi_mps.scene.probes import sensor_points

    l0, D = 0.02, 0.1
    axes = [np.arange(-4, 10) + 0.5] + [np.arange(0, 20) + 0.5] * (dim - 1)
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim) * l0
    kind = np.where(x[:, 0] < 0, WALL, FLUID).astype(np.int32)
    centre = [0.0] + [0.2] * (dim - 1)
    normal = [1.0] + [0.0] * (dim - 1)
    cfg = ProbeCfg(name="s", kind="pressure_sensor", position=centre, normal=normal, diameter=D)
    probe = Probe(cfg, l0, dim, 1000.0, x, kind, re_nd=2.1, beta=0.97)
    pts = sensor_points(centre, normal, D, l0)
    assert np.allclose(pts[:, 0], 0.0) and np.all(np.linalg.norm(pts - centre, axis=1) <= D / 2 + 1e-12)
    assert np.allclose(pts.mean(0), centre)

    def snap(p, keep=None):
        keep = np.ones(len(x), bool) if keep is None else keep
        return {"x": x[keep], "kind": kind[keep], "v": np.zeros_like(x[keep]), "p": p[keep], "n": np.zeros(keep.sum())}

    assert probe(snap(np.full(len(x), 1234.0))) == pytest.approx(1234.0, rel=1e-12)
    p = 1000 * 9.81 * (1.0 - x[:, -1])
    assert probe(snap(p)) == pytest.approx(1000 * 9.81 * (1.0 - 0.2), rel=1e-3)
    # water only below the face's centre (and no particle near the upper half): the wet share
    wet = x[:, -1] < 0.2 - 3 * l0
    near = np.sqrt(((pts[:, None, :] - x[wet][None, :, :]) ** 2).sum(-1)).min(1) < 2.1 * l0
    frac = float(near.mean())
    got = probe(snap(np.full(len(x), 1000.0), wet))
    assert 0.0 < got < 1000.0 and got == pytest.approx(1000.0 * frac, rel=1e-12)
    assert probe(snap(np.full(len(x), 1000.0), np.zeros(len(x), bool))) == 0.0


@pytest.mark.parametrize("dims", [1, 2])
def test_plan_kernel_has_unit_integral(dims):
    """The depth gauge's kernel against a trapezoidal quadrature of the line (plane)."""
    R = 0.3
    g = np.linspace(-R, R, 4001)
    if dims == 1:
        total = np.trapezoid(plan_kernel(np.abs(g), R, 1), g)
    else:
        X, Y = np.meshgrid(g, g)
        total = np.trapezoid(np.trapezoid(plan_kernel(np.hypot(X, Y), R, 2), g), g)
    assert total == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("dim, tol", [(2, 0.004), (3, 0.006)])
@pytest.mark.parametrize("offset", [0.0, 0.23, 0.5])
def test_depth_gauge_reads_still_water_depth(dim, tol, offset):
    """Still water 12 layers deep (a cell-centred lattice) reads 12 l0 at a gauge anywhere
    against the lattice; a broken sheet above it (8 full layers, one every 1.8 l0) adds its
    water, 8 l0, where the contiguous gauge reads its top, 14.4 l0 higher."""
    l0 = 0.01
    side = 24
    ij = lattice(dim, side).astype(float)
    x = (ij[ij[:, -1] < 12] + 0.5) * l0
    gauge = [(side / 2 + offset) * l0] + ([(side / 2 + 0.37) * l0] if dim == 3 else [])
    snap = {"x": x, "kind": np.full(len(x), FLUID, np.int32)}
    cfg = ProbeCfg(name="H", kind="water_level", x=gauge, level="depth")
    probe = Probe(cfg, l0, dim, 1000.0, snap["x"], snap["kind"], re_nd=2.1, beta=0.97)
    assert probe(snap) == pytest.approx(12 * l0, rel=tol)
    sheet = (ij[ij[:, -1] < 8] + 0.5) * l0
    sheet[:, -1] = (13.3 + 1.8 * ij[ij[:, -1] < 8][:, -1]) * l0
    broken = np.vstack([x, sheet])
    snap2 = {"x": broken, "kind": np.full(len(broken), FLUID, np.int32)}
    assert probe(snap2) == pytest.approx(20 * l0, rel=tol)
    contiguous = Probe(ProbeCfg(name="H", kind="water_level", x=gauge), l0, dim, 1000.0,
                       snap2["x"], snap2["kind"], re_nd=2.1, beta=0.97)
    assert contiguous(snap2) == pytest.approx(26.4 * l0, rel=1e-9)
