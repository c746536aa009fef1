"""Sampling a closed surface (:class:`~.mesh.Shape`) on the particle lattice, in kernels.

Over the lattice sites origin + (k + 1/2) l0 of the shape's bounding box (grown by
``reach``), two kernels, one thread per simplex:

* winding -- for each lattice column whose (nudged, see :mod:`.mesh`) vertical line passes
  through the simplex's projection, the crossing height z_c; every site of the column below
  z_c adds the sign of the simplex's outward normal along the line.  A site is inside iff its
  winding number is positive (:meth:`.mesh.Shape.inside`: the parity rule for one closed
  surface, the union where closed shells overlap).
* distance -- for each site in the simplex's box grown by ``reach``, the distance to the
  closest point of the simplex (triangle: Ericson, *Real-Time Collision Detection* §5.1.5;
  segment: clamped projection), kept as an atomic minimum per site.

Cost O(simplices x sites within reach of each) -- grows with the surface, not the volume.
Measured on the development machine (2 cores, CPU backend, f64): ``benchmarks/mesh_sampling.py``
(README, "Geometry and loads").
"""
import numpy as np
import taichi as ti

from .. import backend
from .mesh import _NUDGE


@ti.func
def _closest_triangle(p, a, b, c):
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = ab.dot(ap)
    d2 = ac.dot(ap)
    res = a
    done = d1 <= 0.0 and d2 <= 0.0
    if not done:
        bp = p - b
        d3 = ab.dot(bp)
        d4 = ac.dot(bp)
        if d3 >= 0.0 and d4 <= d3:
            res = b
            done = True
        vc = d1 * d4 - d3 * d2
        if not done and vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            res = a + d1 / (d1 - d3) * ab
            done = True
        cp = p - c
        d5 = ab.dot(cp)
        d6 = ac.dot(cp)
        if not done and d6 >= 0.0 and d5 <= d6:
            res = c
            done = True
        vb = d5 * d2 - d1 * d6
        if not done and vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            res = a + d2 / (d2 - d6) * ac
            done = True
        va = d3 * d6 - d5 * d4
        if not done and va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            res = b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
            done = True
        if not done:
            denom = 1.0 / (va + vb + vc)
            res = a + ab * (vb * denom) + ac * (vc * denom)
    return res


@ti.func
def _closest_segment(p, a, b):
    ab = b - a
    t = ti.min(ti.max((p - a).dot(ab) / ti.max(ab.dot(ab), 1e-300), 0.0), 1.0)
    return a + t * ab


@ti.data_oriented
class LatticeSampler(backend.FieldOwner):
    """Parity and distance of every site of one shape's lattice box."""

    def __init__(self, shape, origin, l0, reach):
        d = shape.dim
        self.dim = d
        self.l0 = float(l0)
        self.reach = float(reach)
        origin = np.asarray(origin, np.float64)
        self.origin = origin
        self.kmin = np.floor((shape.lo - reach - origin) / l0 - 0.5).astype(np.int64)
        kmax = np.ceil((shape.hi + reach - origin) / l0 - 0.5).astype(np.int64)
        self.n = (kmax - self.kmin + 1).astype(np.int64)
        # the lattice's first site, where index 0 lies
        self.base = origin + (self.kmin + 0.5) * l0
        self.n_simplex = len(shape.s)
        fb = self._open_fields()
        self.verts = ti.Vector.field(d, float)
        fb.dense(ti.ij, (self.n_simplex, d)).place(self.verts)
        self.dist = ti.field(float)
        self.winding = ti.field(ti.i32)
        fb.dense(ti.ijk if d == 3 else ti.ij, tuple(int(v) for v in self.n)).place(self.dist, self.winding)
        self._close_fields()
        self.verts.from_numpy(shape.s.astype(backend.np_real()))
        self._run(ti.Vector(self.base.tolist()), ti.Vector([int(v) for v in self.n]),
                  ti.Vector((_NUDGE[: d - 1] * l0).tolist()))

    def _run(self, base, n, nudge):
        self.dist.fill(self.reach)
        self.winding.fill(0)
        self._winding(base, n, nudge, self.l0)
        self._distance(base, n, self.l0, self.reach)

    @ti.kernel
    def _winding(self, base: ti.template(), n: ti.template(), nudge: ti.template(), l0: float):
        d = ti.static(self.dim)
        for s in range(self.n_simplex):
            if ti.static(d == 2):
                a = self.verts[s, 0]
                b = self.verts[s, 1]
                i0 = ti.max(int(ti.ceil((ti.min(a[0], b[0]) - nudge[0] - base[0]) / l0)), 0)
                i1 = ti.min(int(ti.floor((ti.max(a[0], b[0]) - nudge[0] - base[0]) / l0)), n[0] - 1)
                dx = b[0] - a[0]
                # a counter-clockwise edge a -> b has the outward normal (dy, -dx)
                sg = -1 if dx > 0.0 else 1
                if dx != 0.0:
                    for i in range(i0, i1 + 1):
                        qx = base[0] + i * l0 + nudge[0]
                        t = (qx - a[0]) / dx
                        if 0.0 <= t < 1.0:
                            zc = a[1] + t * (b[1] - a[1])
                            top = ti.min(int(ti.ceil((zc - base[1]) / l0)), n[1])
                            for k in range(0, top):
                                ti.atomic_add(self.winding[i, k], sg)
            else:
                a = self.verts[s, 0]
                b = self.verts[s, 1]
                c = self.verts[s, 2]
                area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
                # counter-clockwise seen from outside: the normal's z has the sign of the area
                sg = 1 if area > 0.0 else -1
                if area != 0.0:
                    x0 = ti.min(a[0], b[0], c[0]) - nudge[0] - base[0]
                    x1 = ti.max(a[0], b[0], c[0]) - nudge[0] - base[0]
                    y0 = ti.min(a[1], b[1], c[1]) - nudge[1] - base[1]
                    y1 = ti.max(a[1], b[1], c[1]) - nudge[1] - base[1]
                    i0 = ti.max(int(ti.ceil(x0 / l0)), 0)
                    i1 = ti.min(int(ti.floor(x1 / l0)), n[0] - 1)
                    j0 = ti.max(int(ti.ceil(y0 / l0)), 0)
                    j1 = ti.min(int(ti.floor(y1 / l0)), n[1] - 1)
                    for i, j in ti.ndrange((i0, i1 + 1), (j0, j1 + 1)):
                        qx = base[0] + i * l0 + nudge[0]
                        qy = base[1] + j * l0 + nudge[1]
                        w0 = ((b[0] - qx) * (c[1] - qy) - (b[1] - qy) * (c[0] - qx)) / area
                        w1 = ((c[0] - qx) * (a[1] - qy) - (c[1] - qy) * (a[0] - qx)) / area
                        w2 = 1.0 - w0 - w1
                        if w0 > 0.0 and w1 > 0.0 and w2 > 0.0:
                            zc = w0 * a[2] + w1 * b[2] + w2 * c[2]
                            top = ti.min(int(ti.ceil((zc - base[2]) / l0)), n[2])
                            for k in range(0, top):
                                ti.atomic_add(self.winding[i, j, k], sg)

    @ti.kernel
    def _distance(self, base: ti.template(), n: ti.template(), l0: float, reach: float):
        d = ti.static(self.dim)
        for s in range(self.n_simplex):
            lo = self.verts[s, 0]
            hi = self.verts[s, 0]
            for v in ti.static(range(1, d)):
                lo = ti.min(lo, self.verts[s, v])
                hi = ti.max(hi, self.verts[s, v])
            k0 = ti.Vector.zero(ti.i32, d)
            k1 = ti.Vector.zero(ti.i32, d)
            for ax in ti.static(range(d)):
                k0[ax] = ti.max(int(ti.ceil((lo[ax] - reach - base[ax]) / l0)), 0)
                k1[ax] = ti.min(int(ti.floor((hi[ax] + reach - base[ax]) / l0)), n[ax] - 1)
            if ti.static(d == 2):
                for i, j in ti.ndrange((k0[0], k1[0] + 1), (k0[1], k1[1] + 1)):
                    p = base + ti.Vector([i, j]) * l0
                    q = _closest_segment(p, self.verts[s, 0], self.verts[s, 1])
                    ti.atomic_min(self.dist[i, j], (p - q).norm())
            else:
                for i, j, k in ti.ndrange((k0[0], k1[0] + 1), (k0[1], k1[1] + 1), (k0[2], k1[2] + 1)):
                    p = base + ti.Vector([i, j, k]) * l0
                    q = _closest_triangle(p, self.verts[s, 0], self.verts[s, 1], self.verts[s, 2])
                    ti.atomic_min(self.dist[i, j, k], (p - q).norm())

    def sites(self, mask):
        """Positions of the lattice sites where ``mask`` (an array of the lattice's shape) holds."""
        idx = np.stack(np.nonzero(mask), -1)
        # origin + (k + 1/2) l0, as the box builders compute it (same sites to the bit)
        return self.origin + (self.kmin + idx + 0.5) * self.l0, idx


def sample(shape, origin, l0, reach, skin_only=False, count=False, match_volume=False):
    """(inside sites, their distance to the surface (``reach`` where farther)) of ``shape`` on
    the lattice origin + (k + 1/2) l0 -- with ``skin_only``, those closer than ``reach``
    only; with ``count``, also the number of every inside site (the lattice's volume of the
    shape is that times l0^d) and the sites released by ``match_volume`` ((M, d); none
    without).  ``match_volume``: the sites nearest the surface move across it until the
    inside ones number round(V / l0^d), V the mesh's volume -- inside sites released where
    the lattice holds too many, outside ones taken in where too few, nearest first (distance,
    then site order), from the sites within one spacing of the surface -- so that the solid
    displaces the mesh's volume to one site.  Not where closed shells overlap (a winding
    number above 1: V counts the overlap twice) or where more sites would have to move than
    lie within that spacing.  The fields are freed before returning."""
    s = LatticeSampler(shape, origin, l0, reach)
    try:
        winding = s.winding.to_numpy()
        inside = winding > 0
        dist = s.dist.to_numpy()
        released = np.zeros((0, shape.dim))
        excess = 0
        if match_volume and winding.max() <= 1:
            excess = int(inside.sum()) - int(round(abs(shape.signed_measure()) / l0 ** shape.dim))
            pool = (inside if excess > 0 else ~inside) & (dist < min(l0, reach))
        if excess and abs(excess) <= int(pool.sum()):
            flat = np.flatnonzero(pool.ravel())
            order = flat[np.lexsort((flat, dist.ravel()[flat]))][: abs(excess)]
            moved = np.zeros(inside.size, bool)
            moved[order] = True
            moved = moved.reshape(inside.shape)
            if excess > 0:
                released = s.sites(moved)[0]
            inside ^= moved
        n_inside = int(inside.sum())
        if skin_only:
            inside &= dist < reach
        x, idx = s.sites(inside)
        out = x, dist[tuple(idx.T)].astype(np.float64)
        return out + (n_inside, released) if count else out
    finally:
        s.release()
