"""Particle shifting: Fickian shifting (Lind et al. 2012, J. Comput. Phys. 231) with the free-
surface treatment of the optimized particle shifting (OPS, Khayyer, Gotoh & Shimizu 2017,
J. Comput. Phys. 332), in MPS form.  Applied after the pressure correction when
``numerics.shifting`` is on.

Shift of fluid particle i (r_ij = r_j - r_i, w the MPS weight at re_nd, d the dimension):

    g_i   = d/n0 sum_j [1 + R (w_ij / w(l0))^4] w_ij r_ij / |r_ij|^2     (Lind eq. 19 with the
                                                                          anti-clustering term, R = 0.2)
    dr_i  = -A l0 |u_i| dt g_i                                           (Lind's D = A h |u| dt)

g_i points to where the neighbours crowd, so dr_i moves i down the concentration gradient;
on a perfect lattice g_i = 0.  The anti-clustering term strengthens the push away from a
neighbour closer than l0.  OPS at the free surface: for a surface particle (n* < beta n0 or
the other free-surface criteria of the PPE) and for a particle with a surface neighbour, the
shift keeps only its part tangential to the surface, n_i = -m_i/|m_i| with m_i the plain first
moment (g_i without the anti-clustering term), so a flat surface does not drift outwards and
only clustering moves surface particles; an isolated (spray) particle, n* < 0.3 n0, is not
shifted.  |dr_i| is capped at ``shifting_max`` l0.

Velocity: re-interpolated to the shifted position by a first-order Taylor step with the
corrected velocity gradient (Iribe & Nakaza eq. (17)) over the fluid neighbours: u_i +=
(grad u)_i . dr_i, exact for linear velocity fields.  All shifts and corrections are computed from the unshifted state and
applied together.
"""
import taichi as ti

from .. import backend
from ..mps.operators import moment_matrix_inverse
from ..mps.weights import weight
from ..state import FLUID, M_ALL

ANTI_CLUSTER_R = 0.2
ANTI_CLUSTER_N = 4
SPRAY_RATIO = 0.3


@ti.data_oriented
class Shifting(backend.FieldOwner):
    def __init__(self, state, nb, surface, p):
        """``surface``: the PPE's free-surface flags of the step (a field over particles)."""
        self.state, self.nb, self.surface = state, nb, surface
        self.dim, self.capacity = state.dim, state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.serial_small = backend.serial_loops(state.capacity)
        self.re = p.re_nd
        self.n0 = p.n0_nd
        self.l0 = p.l0
        self.w_l0 = p.re_nd / p.l0 - 1.0
        self.coef = p.shifting_coefficient
        self.max_shift = p.shifting_max * p.l0
        self.guard = p.guard
        fb = self._open_fields()
        self.dr = ti.Vector.field(self.dim, float)
        self.du = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.dr, self.du)
        self._close_fields()

    def _body(self):
        re = self.re
        w_l0 = self.w_l0

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            w = weight(r, re)
            wr = w / (r * r)
            base = wr * rij
            acc.m += base
            acc.g += (1.0 + ANTI_CLUSTER_R * (w / w_l0) ** ANTI_CLUSTER_N) * base
            if self.state.kind[j] == FLUID:
                if self.surface[j] != 0:
                    acc.near = 1
                # the velocity gradient over the fluid's own velocity field: wall particles
                # carry u = 0 (no-slip for the viscous term), which would read as a shear
                # layer and brake every particle shifted towards a wall
                acc.S += wr * rij.outer_product(self.state.v[j] - self.state.v[i])
                acc.C += wr * rij.outer_product(rij)
        return body

    @ti.kernel
    def compute(self, dt: float):
        """dr_i and du_i of every fluid particle (nothing moves yet), in one neighbour pass."""
        self._compute(dt)

    @ti.func
    def _compute(self, dt):
        d = ti.static(self.dim)
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            dr = ti.Vector.zero(float, d)
            du = ti.Vector.zero(float, d)
            if self.state.kind[i] == FLUID and self.state.n[i] >= SPRAY_RATIO * self.n0:
                acc = ti.Struct(m=ti.Vector.zero(float, d), g=ti.Vector.zero(float, d), near=0,
                                S=ti.Matrix.zero(float, d, d), C=ti.Matrix.zero(float, d, d))
                self.nb.for_each_neighbour(i, self.state.x[i], self.re, M_ALL, ti.static(self._body()), acc)
                speed = self.state.v[i].norm()
                dr = -self.coef * self.l0 * speed * dt * (d / self.n0) * acc.g
                if self.surface[i] != 0 or acc.near != 0:
                    mn = acc.m.norm()
                    if mn > 0.0:
                        nrm = acc.m / mn
                        dr -= dr.dot(nrm) * nrm
                    else:
                        dr = ti.Vector.zero(float, d)
                size = dr.norm()
                if size > self.max_shift:
                    dr *= self.max_shift / size
                inv, ok = moment_matrix_inverse(acc.C, self.n0, self.guard)
                du = (inv @ acc.S).transpose() @ dr / self.n0
            self.dr[i] = dr
            self.du[i] = du

    @ti.kernel
    def apply(self):
        self._apply()

    @ti.func
    def _apply(self):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                self.state.x[i] += self.dr[i]
                self.state.v[i] += self.du[i]

    @ti.kernel
    def shift(self, dt: float):
        """compute then apply, in one launch."""
        self._compute(dt)
        self._apply()
