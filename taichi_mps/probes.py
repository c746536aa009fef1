"""Probes: scalar measurements of a particle snapshot, written as probes.csv columns.

Each probe reads the numpy snapshot ``{"x", "v", "p", "kind"}`` (never the solver).
Heights are reported at the top of the highest particle's cell, i.e. its centre + l0/2, so
still water of depth H reads exactly H (fluid blocks are cell-centred lattices).

* ``pressure``        p at a point: the nearest WALL particle's pressure (``nearest_wall``,
                      the seed paper's bottom-centre probe) or the MPS-weighted mean of
                      fluid and wall pressures within re = 2.1 l0 (``kernel``).
* ``surface_height``  highest fluid particle (the seed paper's measure).
* ``surface_median``  median over columns (l0-wide bins of the horizontal coordinates) of
                      each column's highest fluid particle: insensitive to single splashes.
* ``water_level``     gauge at horizontal position x, over the fluid particles within l0 of
                      the vertical line: ``contiguous`` (default) -- the top of the column
                      connected to the lowest of them, a vertical gap over 2 l0 ending it, so
                      spray and a jet passing overhead do not count (what a wave gauge
                      sees); ``highest`` -- the highest of them.
* ``front``           leading fluid particle's distance from a back wall's inner face.
* ``kinetic_energy``  sum 1/2 rho l0^d |u|^2 over fluid particles.
* ``fluid_count``     fluid particles present.
* ``density_error``   mean |n/n0 - 1| over fluid particles that are not on the free surface
                      (n >= beta n0); ``density_mean`` the signed mean n/n0 - 1 (compression).
"""
import numpy as np

from .state import FLUID, WALL
from .weights import lattice_constants


class Probe:
    def __init__(self, cfg, l0, dim, rho, x0, kind0, re_nd=2.1, beta=0.97):
        self.name = cfg.name
        self.kind = cfg.kind
        self.cfg = cfg
        self.l0 = l0
        self.dim = dim
        self.rho = rho
        self.reference = cfg.reference
        self.index = None
        self.n0 = lattice_constants(dim, l0, re_nd * l0).n0
        self.beta = beta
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

    def __call__(self, snap) -> float:
        x, kind = snap["x"], snap["kind"]
        fluid = kind == FLUID
        h = 0.5 * self.l0
        k = self.kind
        if k == "fluid_count":
            return float(fluid.sum())
        if k == "kinetic_energy":
            v = snap["v"][fluid]
            return float(0.5 * self.rho * self.l0 ** self.dim * (v * v).sum())
        if k in ("density_error", "density_mean"):
            n = snap["n"][fluid] / self.n0
            n = n[n >= self.beta]
            if not n.size:
                return float("nan")
            return float(np.abs(n - 1).mean() if k == "density_error" else (n - 1).mean())
        if k == "pressure":
            if self.index is not None:
                return float(snap["p"][self.index])
            re = 2.1 * self.l0
            sel = (kind == FLUID) | (kind == WALL)
            r = np.sqrt(((x[sel] - np.asarray(self.cfg.position)) ** 2).sum(1))
            near = (r < re) & (r > 0)
            w = re / r[near] - 1.0
            return float((w * snap["p"][sel][near]).sum() / w.sum()) if near.any() else float("nan")
        xf = x[fluid]
        if len(xf) == 0:
            return float("nan")
        if k == "surface_height":
            return float(xf[:, -1].max() + h)
        if k == "surface_median":
            cols = np.floor(xf[:, :-1] / self.l0).astype(np.int64)
            _, inv = np.unique(cols, axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            tops = np.full(inv.max() + 1, -np.inf)
            np.maximum.at(tops, inv, xf[:, -1])
            return float(np.median(tops) + h)
        if k == "water_level":
            dist = np.sqrt(((xf[:, :-1] - np.asarray(self.cfg.x)) ** 2).sum(1))
            near = dist < self.l0
            if not near.any():
                return 0.0
            z = np.sort(xf[near, -1])
            if self.cfg.level == "contiguous":
                gaps = np.flatnonzero(np.diff(z) > 2.0 * self.l0)
                if gaps.size:
                    z = z[:gaps[0] + 1]
            return float(z[-1] + h)
        if k == "front":
            return float(xf[:, 0].max() + h - self.cfg.wall)
        raise AssertionError(k)


def make_probes(scene, x0, kind0):
    ph = scene.physics
    n = scene.numerics
    return [Probe(c, scene.particles.l0, scene.particles.dim, ph.rho, x0, kind0, n.re_nd, n.beta)
            for c in scene.probe]
