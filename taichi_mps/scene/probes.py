"""Probes: scalar measurements of a particle snapshot, written as probes.csv columns.

Each probe reads the numpy snapshot ``{"x", "v", "p", "kind"}`` (never the solver).
Heights are reported at the top of the highest particle's cell, i.e. its centre + l0/2, so
still water of depth H reads exactly H (fluid blocks are cell-centred lattices).

* ``pressure``        p at a point: the nearest WALL particle's pressure (``nearest_wall``,
                      the seed paper's bottom-centre probe) or the MPS-weighted mean of
                      fluid and wall pressures within re_nd (``kernel``).
* ``pressure_sensor`` a round transducer of ``diameter`` D flush with a wall at
                      ``position`` (its centre on the wall face), face normal ``normal``
                      (into the fluid): the mean over its face (a disc in 3D, a segment of
                      length D in 2D) of the pressure interpolated at points of a grid of
                      spacing h = min(D/4, l0/2) on it, each the MPS-weighted (Shepard) mean
                      of the fluid and wall particles within re_nd,
                      p(s) = sum_j w(|r_j - s|) p_j / sum_j w(|r_j - s|), a point with no
                      particle near reading 0 (dry: gauge pressure).  With equal weights per
                      point this is the area average (1/A) int_A p dA by the midpoint rule.
* ``surface_height``  highest fluid particle (the seed paper's measure).
* ``surface_median``  median over columns (l0-wide bins of the horizontal coordinates) of
                      each column's highest fluid particle: insensitive to single splashes.
* ``water_level``     gauge at horizontal position x, over the fluid particles within l0 of
                      the vertical line: ``contiguous`` (default) -- the top of the column
                      connected to the lowest of them, a vertical gap over 2 l0 ending it, so
                      spray and a jet passing overhead do not count (what a wave gauge
                      sees); ``highest`` -- the highest of them; ``depth`` -- the
                      equivalent depth, the fluid's volume per unit plan area at x,
                      h = sum_j l0^d W(|x_j' - x|) (x_j' a particle's horizontal coordinates,
                      W the Wendland C2 kernel of the d-1 horizontal dimensions, support
                      DEPTH_SUPPORT l0, normalised to unit integral): the integral over the
                      vertical of the water fraction that a volume-of-fluid code reports as the
                      height, so a thin or broken sheet counts by its water, not its top (still
                      water of depth H reads H to 0.6% at any gauge position, tests/test_probes.py;
                      a gauge closer than DEPTH_SUPPORT l0 to a wall reads low, the wall side
                      of its disc being dry).
* ``front``           leading fluid particle's distance from a back wall's inner face
                      (``body = "connected"``: of the largest connected body's, :mod:`.bodies`).
* ``kinetic_energy``  sum 1/2 rho l0^d |u|^2 over fluid particles.
* ``fluid_count``     fluid particles present.
* ``density_error``   mean |n/n0 - 1| over fluid particles that are not on the free surface
                      (n >= beta n0); ``density_mean`` the signed mean n/n0 - 1 (compression).
"""
from typing import Callable, Dict

import numpy as np

from ..state import FLUID, WALL
from ..mps.weights import lattice_constants
from .bodies import largest_body
from .energy import kinetic_energy

PRESSURE_METHODS = ("nearest_wall", "kernel")
WATER_LEVELS = ("contiguous", "highest", "depth")
BODY_LINK = 1.5  # in l0: neighbours on the lattice (1 l0) and a compressed diagonal (1.41) link
# in l0: the depth gauge's averaging radius: a still lattice's reading is within 0.4% (2D) /
# 0.6% (3D) of its depth at any gauge position (2 l0: 1.6% / 3.8%), tests/test_probes.py
DEPTH_SUPPORT = 3.0

# kind -> function(probe, snap) -> float; one function per kind, registered below
_KINDS: Dict[str, Callable] = {}


def probe_kind(name):
    """Register the measurement of probe kind ``name``."""
    def register(fn):
        _KINDS[name] = fn
        return fn
    return register


class Probe:
    """One configured probe: its settings, the lattice constants it needs, and (for a
    nearest-wall pressure probe) the wall particle it reads, chosen at t = 0."""

    def __init__(self, cfg, l0, dim, rho, x0, kind0, *, re_nd, beta, frame=None):
        """``frame``: the :class:`~taichi_mps.solver.motion.Motion` of the solid the probe is
        fixed to (``[[probe]] frame``): it then measures in the frame that solid was built in."""
        self.name = cfg.name
        self.frame = frame
        self.kind = cfg.kind
        self.cfg = cfg
        self.l0 = l0
        self.dim = dim
        self.rho = rho
        self.reference = cfg.reference
        self.index = None
        self.re = re_nd * l0
        self.n0 = lattice_constants(dim, l0, self.re).n0
        self.beta = beta
        self.measure = _KINDS[cfg.kind]
        if cfg.kind == "pressure_sensor":
            self.points = sensor_points(cfg.position, cfg.normal, cfg.diameter, l0)
        if cfg.kind == "pressure" and cfg.method == "nearest_wall":
            walls = np.flatnonzero(kind0 == WALL)
            if len(walls) == 0:
                raise ValueError(f"probe {cfg.name}: nearest_wall needs wall particles")
            pos = np.asarray(cfg.position)
            self.index = int(walls[np.argmin(((x0[walls] - pos) ** 2).sum(1))])

    def describe(self) -> dict:
        out = {"kind": self.kind, "reference": self.reference}
        if self.index is not None:
            out["particle"] = self.index
        return out

    def __call__(self, snap, t: float = 0.0) -> float:
        """The probe's value in the snapshot ``snap`` taken at time ``t``."""
        if self.frame is not None:
            snap = dict(snap, x=self.frame.to_built(snap["x"], t))
        return self.measure(self, snap)


def _fluid_x(snap):
    return snap["x"][snap["kind"] == FLUID]


@probe_kind("pressure")
def _pressure(pr, snap):
    if pr.index is not None:
        return float(snap["p"][pr.index])
    x, kind = snap["x"], snap["kind"]
    sel = (kind == FLUID) | (kind == WALL)
    r = np.sqrt(((x[sel] - np.asarray(pr.cfg.position)) ** 2).sum(1))
    near = (r < pr.re) & (r > 0)
    w = pr.re / r[near] - 1.0
    return float((w * snap["p"][sel][near]).sum() / w.sum()) if near.any() else float("nan")


def sensor_points(centre, normal, diameter, l0):
    """Points of a grid of spacing min(D/4, l0/2) on a sensor's face (disc in 3D, segment in
    2D) of diameter D centred at ``centre`` with face normal ``normal``; just the centre for D = 0."""
    c = np.asarray(centre, np.float64)
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    if diameter <= 0.0:
        return c[None, :]
    h = min(diameter / 4.0, l0 / 2.0)
    m = int(np.ceil(0.5 * diameter / h))
    u = (np.arange(-m, m + 1) * h)
    if len(c) == 2:
        t = np.array([-n[1], n[0]])
        u = u[np.abs(u) <= 0.5 * diameter + 1e-12]
        return c + u[:, None] * t
    a = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    inside = uu ** 2 + vv ** 2 <= (0.5 * diameter) ** 2 + 1e-12
    return c + uu[inside][:, None] * t1 + vv[inside][:, None] * t2


@probe_kind("pressure_sensor")
def _pressure_sensor(pr, snap):
    x, kind = snap["x"], snap["kind"]
    sel = np.flatnonzero((kind == FLUID) | (kind == WALL))
    centre = np.asarray(pr.cfg.position)
    reach = 0.5 * pr.cfg.diameter + pr.re
    sel = sel[((x[sel] - centre) ** 2).sum(1) < reach * reach]
    if not len(sel):
        return 0.0
    r = np.sqrt(((x[sel][None, :, :] - pr.points[:, None, :]) ** 2).sum(-1))
    w = np.where((r < pr.re) & (r > 0), pr.re / np.maximum(r, 1e-300) - 1.0, 0.0)
    ws = w.sum(1)
    p = np.where(ws > 0, (w * snap["p"][sel][None, :]).sum(1) / np.where(ws > 0, ws, 1.0), 0.0)
    return float(p.mean())


@probe_kind("surface_height")
def _surface_height(pr, snap):
    xf = _fluid_x(snap)
    return float(xf[:, -1].max() + 0.5 * pr.l0) if len(xf) else float("nan")


@probe_kind("surface_median")
def _surface_median(pr, snap):
    xf = _fluid_x(snap)
    if not len(xf):
        return float("nan")
    cols = np.floor(xf[:, :-1] / pr.l0).astype(np.int64)
    _, inv = np.unique(cols, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    tops = np.full(inv.max() + 1, -np.inf)
    np.maximum.at(tops, inv, xf[:, -1])
    return float(np.median(tops) + 0.5 * pr.l0)


def plan_kernel(r, support, dims):
    """Wendland C2 kernel of ``dims`` (1 or 2) dimensions with compact support ``support``,
    normalised so that its integral over the line (plane) is 1: W = (5/4R) (1-q)^3 (1+3q) in
    1D, (7/(pi R^2)) (1-q)^4 (1+4q) in 2D, q = r/R < 1 (Wendland 1995; Dehnen & Aly 2012,
    table 1)."""
    q = np.minimum(np.asarray(r, np.float64) / support, 1.0)
    if dims == 1:
        return 1.25 / support * (1 - q) ** 3 * (1 + 3 * q)
    return 7.0 / (np.pi * support ** 2) * (1 - q) ** 4 * (1 + 4 * q)


@probe_kind("water_level")
def _water_level(pr, snap):
    xf = _fluid_x(snap)
    if not len(xf):
        return float("nan")
    dist = np.sqrt(((xf[:, :-1] - np.asarray(pr.cfg.x)) ** 2).sum(1))
    if pr.cfg.level == "depth":
        support = DEPTH_SUPPORT * pr.l0
        near = dist < support
        return float(pr.l0 ** pr.dim * plan_kernel(dist[near], support, pr.dim - 1).sum())
    near = dist < pr.l0
    if not near.any():
        return 0.0
    z = np.sort(xf[near, -1])
    if pr.cfg.level == "contiguous":
        gaps = np.flatnonzero(np.diff(z) > 2.0 * pr.l0)
        if gaps.size:
            z = z[:gaps[0] + 1]
    return float(z[-1] + 0.5 * pr.l0)


@probe_kind("front")
def _front(pr, snap):
    xf = _fluid_x(snap)
    if not len(xf):
        return float("nan")
    if pr.cfg.body == "connected":
        xf = xf[largest_body(xf, BODY_LINK * pr.l0)]
    return float(xf[:, 0].max() + 0.5 * pr.l0 - pr.cfg.wall)


@probe_kind("kinetic_energy")
def _kinetic_energy(pr, snap):
    return kinetic_energy(pr.rho, pr.l0, pr.dim, snap["v"][snap["kind"] == FLUID])


@probe_kind("fluid_count")
def _fluid_count(pr, snap):
    return float((snap["kind"] == FLUID).sum())


def _compression(pr, snap):
    n = snap["n"][snap["kind"] == FLUID] / pr.n0
    return n[n >= pr.beta]


@probe_kind("density_error")
def _density_error(pr, snap):
    n = _compression(pr, snap)
    return float(np.abs(n - 1).mean()) if n.size else float("nan")


@probe_kind("density_mean")
def _density_mean(pr, snap):
    n = _compression(pr, snap)
    return float((n - 1).mean()) if n.size else float("nan")


PROBE_KINDS = tuple(_KINDS)


def make_probes(scene, x0, kind0, motions=()):
    """The scene's probes; ``motions``: the built scene's (wall index, ids, Motion) entries, for
    the probes fixed to a moving solid."""
    ph = scene.physics
    n = scene.numerics
    # (a solid whose frame the run is in does not move: its probes need no transform)
    by_solid = {scene.wall[w].name: m for w, _, m in (motions or ()) if m.apply == "walls"}
    return [Probe(c, scene.particles.l0, scene.particles.dim, ph.rho, x0, kind0, re_nd=n.re_nd, beta=n.beta,
                  frame=by_solid.get(c.frame) if c.frame else None)
            for c in scene.probe]
