"""The fluid's mechanical energy budget and particle-quality figures of a snapshot.

Energy (per unit depth in 2D), with m = rho l0^d the mass of a particle:

    E_k = sum_i 1/2 m |u_i|^2,    E_p = -sum_i m g . x_i,    E = E_k + E_p   (fluid only)

A particle removed from the run (it left the domain or crossed a wall) keeps the energy it
had when it was removed: its position and velocity are frozen in the state from then on, and
their sum over the removed particles is ``E_removed``.  The budget is

    E_change = E(t) + E_removed(t) - E(0) - W_solids(t),

which no removal changes, and which (a difference of potential energies over the same
particles) does not depend on where the scene's origin is; ``W_solids`` is the work solids in
prescribed motion did on the fluid (:mod:`taichi_mps.solver.moving`; 0 with fixed walls).  A
gravity-driven flow can only lose mechanical energy, or what moving walls gave it:
E_change <= 0 (the numerical scheme may not create any).  ``growth`` is E_change as a fraction of the energy ``scale``: the
potential energy the fluid releases when it settles flat in its container,

    E_released = M g (z_c0 - z_floor - h/2),   h = N l0^d / A,

with M = N m, z_c0 the initial centre of mass height, A the plan area of the first tank
that holds the fluid and z_floor its floor (gravity along the last axis).  With obstacles
(box or mesh solids) standing in the tank, z_floor + h/2 is replaced by the mean height of
the N lowest sites of the tank's lattice that no obstacle holds (the water settles round them).  Where that is
undefined (no tank, gravity not vertical, nothing to release: a still tank) the scale is
M |g| l0, the energy of the fluid settling by one spacing; without gravity growth is NaN and
only E - E(0) is reported.  The health check (:mod:`taichi_mps.solver.health`) applies the
same scale to E - E(0) summed on the device every step.

Particle quality:

* ``speed_ratio``: max |u| over the fluid divided by sqrt(2 g H), H the initial fluid's
  height span (the dam-break speed scale);
* ``close_fraction``: fraction of fluid particles with another particle closer than 0.5 l0;
* ``surface_fraction``: fraction of fluid particles with n < beta n0 (the density criterion of
  the free surface, from the snapshot alone; the PPE's Dirichlet rows also pass the scan cone,
  ``numerics.surface_cone``);
* ``spray_fraction``: fraction of fluid particles with n < 0.3 n0 (isolated: less than a
  third of a full neighbourhood; a particle on a flat surface has about 0.6 n0).
"""
import math
import os

import numpy as np

from ..mps.weights import lattice_constants
from ..state import FLUID, REMOVED
from .geometry import _lattice

SPRAY_RATIO = 0.3
CLOSE_RATIO = 0.5


def kinetic_energy(rho, l0, dim, v) -> float:
    """sum 1/2 rho l0^d |u|^2 over the velocities ``v`` (the fluid's, per unit depth in 2D)."""
    return float(0.5 * rho * l0 ** dim * (v * v).sum())


class EnergyBudget:
    def __init__(self, scene, x0, kind0, v0=None, solids=None):
        """``solids``: the scene's obstacles as :func:`obstacles` gives them (a built scene's;
        read from the scene when not given)."""
        d = scene.particles.dim
        self.dim = d
        self.l0 = scene.particles.l0
        self.rho = scene.physics.rho
        self.m = self.rho * self.l0 ** d
        g = scene.physics.gravity or [0.0] * (d - 1) + [-9.81]
        self.g = np.asarray(g, np.float64)
        self.gnorm = float(np.linalg.norm(self.g))
        self.n0 = lattice_constants(d, self.l0, scene.numerics.re_nd * self.l0).n0
        self.beta = scene.numerics.beta
        fluid = kind0 == FLUID
        # the particles the run starts with; only fluid is ever removed, so a removed one
        # among them was fluid (slots past them are unused capacity)
        self.n_start = len(kind0)
        xf = x0[fluid]
        v = np.zeros_like(xf) if v0 is None else v0[fluid]
        self.e0 = self._kinetic(v) + self._potential(xf)
        height = float(xf[:, -1].max() - xf[:, -1].min() + self.l0) if len(xf) else 0.0
        self.speed_scale = math.sqrt(2.0 * self.gnorm * height) if self.gnorm > 0 and height > 0 else float("nan")
        self.released = self._released(scene, xf, obstacles(scene) if solids is None else solids)
        if self.released == self.released:
            self.scale, self.scale_name = self.released, "the energy it can release"
        elif self.gnorm > 0 and len(xf):
            self.scale = len(xf) * self.m * self.gnorm * self.l0
            self.scale_name = "M g l0 (it can release none: the energy of settling by one spacing)"
        else:
            self.scale, self.scale_name = float("nan"), ""

    def _kinetic(self, v):
        return kinetic_energy(self.rho, self.l0, self.dim, v)

    def _potential(self, x):
        return float(-self.m * (x @ self.g).sum())

    def _released(self, scene, xf, obstacles):
        vertical = self.gnorm > 0 and np.allclose(self.g[:-1], 0.0) and self.g[-1] < 0
        if not vertical or not len(xf):
            return float("nan")
        for w in scene.wall:
            if w.type != "tank":
                continue
            lo, hi = np.asarray(w.lo), np.asarray(w.hi)
            if np.all(xf[:, :-1] >= lo[:-1]) and np.all(xf[:, :-1] <= hi[:-1]):
                z_settled = self._settled_height(lo, hi, len(xf), obstacles)
                out = len(xf) * self.m * self.gnorm * (float(xf[:, -1].mean()) - z_settled)
                # a still tank's is zero to round-off: nothing to release
                return out if out > 1e-6 * len(xf) * self.m * self.gnorm * self.l0 else float("nan")
        return float("nan")

    def _settled_height(self, lo, hi, n, obstacles):
        """Centre-of-mass height of n particles lying flat in the tank lo..hi: lo + h/2 with
        h = n l0^d / A; with obstacles standing in the tank, the mean height of the n lowest
        sites of the tank's l0 lattice that no obstacle occupies (the water fills round them)."""
        l0 = self.l0
        blocking = [(a, b, inside) for a, b, inside in obstacles if np.all(b > lo) and np.all(a < hi)]
        if not blocking:
            h = n * l0 ** self.dim / float(np.prod(hi[:-1] - lo[:-1]))
            return float(lo[-1] + 0.5 * h)
        sites = _lattice(lo, hi, l0)
        free = np.ones(len(sites), bool)
        for _, _, inside in blocking:
            free &= ~inside(sites)
        z = np.sort(sites[free, -1])
        if len(z) < n:  # the tank (as drawn) cannot hold it flat: nothing to compare with
            return float("inf")
        return float(z[:n].mean())

    def measure(self, snap, work: float = 0.0) -> dict:
        """The budget and the quality figures of a snapshot; ``work``: W, what solids in
        prescribed motion have done on the fluid since the start (it leaves the budget)."""
        fluid = snap["kind"] == FLUID
        x, v = snap["x"][fluid], snap["v"][fluid]
        ek, ep = self._kinetic(v), self._potential(x)
        gone = snap["kind"][: self.n_start] == REMOVED
        removed = self._kinetic(snap["v"][: self.n_start][gone]) + self._potential(snap["x"][: self.n_start][gone])
        change = ek + ep + removed - self.e0 - work
        growth = change / self.scale if self.scale == self.scale else float("nan")
        vmax = float(np.sqrt((v * v).sum(1)).max()) if len(v) else 0.0
        n = snap["n"][fluid]
        count = max(len(n), 1)
        # before the first step the number density has not been computed (all zero)
        known = bool(len(n)) and float(n.max()) > 0.0
        return {
            "kinetic": ek, "potential": ep, "removed": removed, "work": float(work), "total": ek + ep,
            "change": change,
            "growth": growth,
            "speed_ratio": vmax / self.speed_scale if self.speed_scale == self.speed_scale else float("nan"),
            "surface_fraction": float((n < self.beta * self.n0).sum()) / count if known else float("nan"),
            "spray_fraction": float((n < SPRAY_RATIO * self.n0).sum()) / count if known else float("nan"),
            "close_fraction": close_fraction(snap["x"], fluid, CLOSE_RATIO * self.l0),
        }


def obstacles(scene, shapes=None):
    """(lo, hi, inside(points) -> mask) of every box and mesh solid of the scene, in order;
    ``shapes``: the mesh solids' shapes by wall index, as built (read from their files if not
    given)."""
    from .mesh import shape_of

    out = []
    for i, w in enumerate(scene.wall):
        if w.type == "box":
            a, b = np.asarray(w.lo, float), np.asarray(w.hi, float)
            out.append((a, b, lambda p, a=a, b=b: np.all((p > a) & (p < b), axis=1)))
        elif w.type == "mesh":
            shape = (shapes or {}).get(i)
            if shape is None:
                path = scene.source_path or scene.name
                shape = shape_of(w, scene.particles.dim, os.path.dirname(os.path.abspath(path)), f"{path}: wall[{i}]")
            out.append((shape.lo, shape.hi, lambda p, s=shape: s.inside(p, scene.particles.l0)))
    return out


def close_fraction(x, fluid, dist):
    """Fraction of the fluid particles with another particle (any kind) closer than ``dist``,
    by a cell hash of side ``dist`` (pairs closer than it lie in adjacent cells)."""
    nf = int(fluid.sum())
    if nf == 0:
        return 0.0
    cells = np.floor(x / dist).astype(np.int64)
    cells -= cells.min(0)
    ext = cells.max(0) + 3
    key = np.zeros(len(x), np.int64)
    for k in range(x.shape[1]):
        key = key * int(ext[k]) + cells[:, k] + 1
    order = np.argsort(key, kind="stable")
    skey = key[order]
    close = np.zeros(len(x), bool)
    fi = np.flatnonzero(fluid)
    offsets = np.stack(np.meshgrid(*[[-1, 0, 1]] * x.shape[1], indexing="ij"), -1).reshape(-1, x.shape[1])
    for off in offsets:
        shift = 0
        for k in range(x.shape[1]):
            shift = shift * int(ext[k]) + int(off[k])
        target = key[fi] + shift
        start = np.searchsorted(skey, target, "left")
        end = np.searchsorted(skey, target, "right")
        width = int((end - start).max()) if len(start) else 0
        for t in range(width):
            has = start + t < end
            j = order[np.minimum(start + t, len(order) - 1)]
            ok = has & (j != fi)
            r2 = ((x[fi] - x[j]) ** 2).sum(1)
            close[fi[ok & (r2 < dist * dist)]] = True
    return float(close[fi].sum()) / nf
