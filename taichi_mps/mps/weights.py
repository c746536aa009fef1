"""MPS weight function and the ideal-lattice constants n0, lambda and N0.

Weight (Koshizuka & Oka 1996, Nucl. Sci. Eng. 123; Iribe & Nakaza eq. (3) as intended)::

    w(r) = re / r - 1    for 0 < r < re,   0 otherwise.

``n0`` (reference number density, Iribe & Nakaza eq. (4) on the ideal lattice) and
``lambda`` (Laplacian correction, Koshizuka & Oka 1996)::

    n0 = sum_j w(|r_j|),      lambda = sum_j |r_j|^2 w(|r_j|) / sum_j w(|r_j|)

are evaluated at an interior point of the square (2D) / cubic (3D) lattice of spacing l0.

The smooth weight of the source's density error (``numerics.pnd_kernel = "wendland"``) is
Wendland's C2 function (Wendland 1995, Adv. Comput. Math. 4, the 2D/3D C2 member)::

    W(r) = (1 - q)^4 (1 + 4 q),   q = r / re < 1,

which vanishes with its slope at re.  Random displacements of the particles raise a number
density by about 1/2 sum_j lap w(r_ij) sigma^2; for a weight that vanishes smoothly that sum
tends to the integral of lap W over the support, zero, as the support widens, whereas
w = re/r - 1 ends with the slope -1/re.  How much less W is biased at a given radius is
measured by ``benchmarks/density_bias.py`` (docs/studies/2026-12-23-sloshing-energy.md).
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti


@ti.func
def weight(r, re):
    """w(r) = re/r - 1 on (0, re), else 0."""
    w = 0.0
    if r > 0.0 and r < re:
        w = re / r - 1.0
    return w


@ti.func
def wendland(r, re):
    """W(r) = (1 - r/re)^4 (1 + 4 r/re) on (0, re), else 0 (Wendland 1995, C2)."""
    w = 0.0
    if r > 0.0 and r < re:
        q = r / re
        w = (1.0 - q) ** 4 * (1.0 + 4.0 * q)
    return w


def wendland_n0(dim: int, l0: float, re: float) -> float:
    """sum_j W(|r_j|) on the ideal lattice (the reference of the smooth density)."""
    q = np.linalg.norm(lattice_offsets(dim, l0, re), axis=1) / re
    return float(((1.0 - q) ** 4 * (1.0 + 4.0 * q)).sum())


@dataclass(frozen=True)
class LatticeConstants:
    """Constants of one radius on the ideal lattice: n0, lambda, neighbour count N0."""

    re: float
    n0: float
    lam: float
    count: int


def lattice_offsets(dim: int, l0: float, re: float) -> np.ndarray:
    """Offsets of the ideal lattice points within 0 < |r| < re of a lattice point."""
    if dim not in (2, 3):
        raise ValueError(f"dim = {dim!r}: expected 2 or 3")
    if not (l0 > 0 and re > 0):
        raise ValueError("l0 and re must be positive")
    k = int(math.ceil(re / l0)) + 1
    axis = np.arange(-k, k + 1, dtype=np.float64) * l0
    pts = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    r = np.linalg.norm(pts, axis=1)
    return pts[(r > 0) & (r < re)]


def lattice_constants(dim: int, l0: float, re: float) -> LatticeConstants:
    """n0, lambda and neighbour count of radius ``re`` on the ideal lattice of spacing l0."""
    pts = lattice_offsets(dim, l0, re)
    r = np.linalg.norm(pts, axis=1)
    w = re / r - 1.0
    return LatticeConstants(re=float(re), n0=float(w.sum()), lam=float((r**2 * w).sum() / w.sum()),
                            count=int(len(pts)))
