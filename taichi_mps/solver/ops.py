"""Numpy-in, numpy-out MPS operators on arbitrary point clouds.

Every point is a neighbour candidate of every other (no particle kinds); ``re = re_ratio*l0``;
``n0`` and ``lambda`` come from the ideal lattice of spacing ``l0`` (:mod:`weights`).
Requires :func:`taichi_mps.init` first.  Results are in the precision chosen there.

>>> import taichi_mps as tm
>>> tm.init(arch="cpu", precision="f64")
>>> tm.ops.gradient(points, values, l0, re_ratio=2.1, method="corrected")   # (N, d)
"""

import math

import numpy as np
import taichi as ti

from .. import backend
from ..mps import operators
from ..search.grid import NeighbourGrid
from ..state import FLUID, ParticleState
from ..mps.weights import lattice_constants

#: det(C)/(tr C/d)^d below which the corrected gradient falls back to the standard one.
DEFAULT_GUARD = 1e-3
METHODS = ("corrected", "standard")
_M = 1 << FLUID


@ti.data_oriented
class _Cloud(backend.FieldOwner):
    """A reusable point-cloud workspace: state, grid and in/out fields of one capacity."""

    def __init__(self, dim: int, capacity: int, max_cells: int):
        self.dim = dim
        self.state = ParticleState(capacity, dim)
        self.grid = NeighbourGrid(self.state, [0.0] * dim, [1.0] * dim, 1.0, max_cells=max_cells)
        fb = self._open_fields()
        self.s_in = ti.field(float)
        self.s_out = ti.field(float)
        self.v_in = ti.Vector.field(dim, float)
        self.v_out = ti.Vector.field(dim, float)
        fb.dense(ti.i, capacity).place(self.s_in, self.s_out, self.v_in, self.v_out)
        self._close_fields()

    @ti.kernel
    def number_density(self, re: float):
        for i in range(self.state.capacity):
            if self.state.kind[i] == FLUID:
                self.s_out[i] = operators.number_density(self.grid, i, re, _M)

    @ti.kernel
    def gradient(self, re: float, n0: float, corrected: ti.template(), guard: float):
        for i in range(self.state.capacity):
            if self.state.kind[i] == FLUID:
                self.v_out[i] = operators.gradient(self.grid, i, self.s_in, re, n0, _M, corrected, guard)

    @ti.kernel
    def divergence(self, re: float, n0: float, corrected: ti.template(), guard: float):
        for i in range(self.state.capacity):
            if self.state.kind[i] == FLUID:
                self.s_out[i] = operators.divergence(self.grid, i, self.v_in, re, n0, _M, corrected, guard)

    @ti.kernel
    def laplacian(self, re: float, n0: float, lam: float):
        for i in range(self.state.capacity):
            if self.state.kind[i] == FLUID:
                self.s_out[i] = operators.laplacian(self.grid, i, self.s_in, re, n0, lam, _M)


_clouds: dict = {}


def _bucket(n: int) -> int:
    return 1 << max(6, int(math.ceil(math.log2(max(n, 1)))))


def _cloud_for(points: np.ndarray, re: float) -> _Cloud:
    n, dim = points.shape
    lo = points.min(axis=0) - re
    hi = points.max(axis=0) + re
    cells = int(np.prod(np.maximum(1, np.ceil((hi - lo) / re))))
    key = (backend.generation(), dim, _bucket(n), _bucket(cells))
    cloud = _clouds.get(key)
    if cloud is None:
        if any(k[0] != key[0] for k in _clouds):
            _clouds.clear()  # fields of an earlier Taichi runtime: already invalid
        cloud = _clouds[key] = _Cloud(dim, key[2], key[3])
    cloud.grid.set_box(lo, hi, re)
    cloud.state.load(points, np.full(n, FLUID, np.int32))
    removed = cloud.grid.build()
    assert removed == 0, "point outside its own bounding box"
    return cloud


def _check_points(points, l0, re_ratio) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 1:
        raise ValueError(f"points must have shape (N, d) with N >= 1 and d in (2, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or Inf")
    for name, val in (("l0", l0), ("re_ratio", re_ratio)):
        if not isinstance(val, (int, float, np.floating, np.integer)) or not math.isfinite(val) or val <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {val!r}")
    return np.ascontiguousarray(pts)


def _check_values(values, n, shape_tail, what) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,) + shape_tail:
        raise ValueError(f"{what} must have shape {(n,) + shape_tail}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contain NaN or Inf")
    return np.ascontiguousarray(arr.astype(backend.np_real()))


def _check_method(method):
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: expected one of {', '.join(METHODS)}")


def _pad(arr: np.ndarray, capacity: int) -> np.ndarray:
    out = np.zeros((capacity,) + arr.shape[1:], arr.dtype)
    out[: len(arr)] = arr
    return out


def number_density(points, l0, re_ratio=2.1) -> np.ndarray:
    """Particle number density n_i = sum_j w(|r_j - r_i|), shape (N,)."""
    pts = _check_points(points, l0, re_ratio)
    re = re_ratio * l0
    cloud = _cloud_for(pts, re)
    cloud.number_density(re)
    return cloud.s_out.to_numpy()[: len(pts)]


def gradient(points, values, l0, re_ratio=2.1, method="corrected", guard=DEFAULT_GUARD) -> np.ndarray:
    """Gradient of a scalar field, shape (N, d): eq. (17) (``corrected``) or eq. (1)."""
    pts = _check_points(points, l0, re_ratio)
    _check_method(method)
    vals = _check_values(values, len(pts), (), "values")
    re = re_ratio * l0
    lc = lattice_constants(pts.shape[1], l0, re)
    cloud = _cloud_for(pts, re)
    cloud.s_in.from_numpy(_pad(vals, cloud.state.capacity))
    cloud.gradient(re, lc.n0, method == "corrected", guard)
    return cloud.v_out.to_numpy()[: len(pts)]


def divergence(points, vectors, l0, re_ratio=2.1, method="corrected", guard=DEFAULT_GUARD) -> np.ndarray:
    """Divergence of a vector field, shape (N,): trace of the (corrected) gradient tensor."""
    pts = _check_points(points, l0, re_ratio)
    _check_method(method)
    vecs = _check_values(vectors, len(pts), (pts.shape[1],), "vectors")
    re = re_ratio * l0
    lc = lattice_constants(pts.shape[1], l0, re)
    cloud = _cloud_for(pts, re)
    cloud.v_in.from_numpy(_pad(vecs, cloud.state.capacity))
    cloud.divergence(re, lc.n0, method == "corrected", guard)
    return cloud.s_out.to_numpy()[: len(pts)]


def laplacian(points, values, l0, re_ratio=3.1) -> np.ndarray:
    """MPS Laplacian 2d/(lambda n0) sum (phi_j - phi_i) w_ij (eq. (2)), shape (N,)."""
    pts = _check_points(points, l0, re_ratio)
    vals = _check_values(values, len(pts), (), "values")
    re = re_ratio * l0
    lc = lattice_constants(pts.shape[1], l0, re)
    cloud = _cloud_for(pts, re)
    cloud.s_in.from_numpy(_pad(vals, cloud.state.capacity))
    cloud.laplacian(re, lc.n0, lc.lam)
    return cloud.s_out.to_numpy()[: len(pts)]
