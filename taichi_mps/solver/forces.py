"""The pressure force the fluid exerts on each wall particle, from the discretisation that
moves the fluid.

The step accelerates fluid particle i by a_i = -(1/rho) <grad p>_i with (eqs. (1)/(17))

    <grad p>_i = (1/n0) sum_j (p_j - p^_i) M_i r_ij w_ij / |r_ij|^2,    M_i = C_i^{-1} or d I,

over fluid and wall neighbours.  Written as

    <grad p>_i = (1/n0) sum_j (p_i + p_j) M_i r_ij w_ij / |r_ij|^2  -  (p_i + p^_i) (1/n0) sum_j M_i r_ij w_ij / |r_ij|^2,

the first sum is a sum of pair terms and the second vanishes wherever i's neighbourhood is
complete -- next to a wall it is, because the wall particles complete it.  The pair term is
the momentum pair (i, j) exchanges (with M = d I it is the antisymmetric CMPS pair force,
Khayyer & Gotoh 2008, Coastal Eng. 55), so wall particle j of a solid receives the reaction

    f_j = V0 / n0 sum_{i fluid} (p_i + p_j) M_i r_ij w_ij / |r_ij|^2,     V0 = l0^d

(r_ij = r_j - r_i points from the fluid into the wall: f_j pushes the wall away from the
fluid).  Summed over a solid, sum_j f_j is the discrete counterpart of the surface integral
of p n: on a lattice, sum over the pairs across a plane of (d/n0) r_x w / r^2 V0 is half the
plane's area, and (p_i + p_j) counts the pressure twice.  Only the pressure force is
included (the viscous one is O(nu u / l0) on the wall and left out).
"""
import taichi as ti

from .. import backend
from ..mps import operators
from ..mps.weights import weight
from ..state import FLUID, M_SOLVE, M_WALL


@ti.data_oriented
class WallForces(backend.FieldOwner):
    """``f``: the pressure force on every wall particle (zero elsewhere), per :meth:`compute`."""

    def __init__(self, state, nb, p):
        self.state = state
        self.nb = nb
        self.dim = state.dim
        self.capacity = state.capacity
        self.re = p.re_grad
        self.n0 = p.n0_grad
        self.guard = p.guard
        self.corrected = p.pressure_gradient == "corrected"
        self.scale = p.l0 ** p.dim / p.n0_grad
        fb = self._open_fields()
        self.f = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.f)
        self._close_fields()

    def _pair_body(self):
        re = self.re
        p = self.state.p
        f = self.f
        scale = self.scale

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            wr = weight(r, re) / (r * r)
            f[j] += scale * (p[i] + p[j]) * wr * (acc.M @ rij)
        return body

    @ti.kernel
    def compute(self):
        for j in range(self.capacity):
            self.f[j] = ti.Vector.zero(float, self.dim)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                # M_i over the neighbours the pressure gradient uses (fluid and wall)
                acc = ti.Struct(M=operators.force_matrix(self.nb, i, self.re, self.n0, M_SOLVE,
                                                          ti.static(self.corrected), self.guard))
                self.nb.for_each_neighbour(i, self.state.x[i], self.re, M_WALL, ti.static(self._pair_body()), acc)
