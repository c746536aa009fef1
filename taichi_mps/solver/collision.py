"""Dynamic particle collision (DPC): Jandaghian & Shakibaeinia (2020, Comput. Methods Appl.
Mech. Engrg. 360, 112771), in the pair form of Jandaghian, Siaben & Shakibaeinia (2021,
arXiv:2110.10076, eqs. for delta v^DPC), between fluid particles.  Applied after the pressure
correction when ``numerics.collision_model = "dynamic"``; walls and dummies keep Koshizuka's
fixed-distance model (:meth:`.step.StepKernels.collision`, below ``collision_ratio`` l0).

For fluid particle i and every fluid neighbour j closer than l0 (r_ij = r_j - r_i, n_ij =
r_ij/|r_ij|, u_n = (u_i - u_j) . n_ij, positive when the pair approaches; w the MPS weight
l0/r - 1 with re = l0):

    chi_ij = sqrt(w(|r_ij|) / w(l0/2))                       (1 at l0/2, 0 at l0)
    k_ij   = chi_ij  for 0.5 <= |r_ij|/l0 < 1,   1 below      (the dynamic collision coefficient)
    approaching (u_n > 0):
        du_i = -k_ij (1 + e) (1/2) u_n n_ij                    (a collision of restitution e)

then u_i += du_i, r_i += dt du_i, all du from the same state (chi is evaluated at no less
than eta = 0.1 l0).  The paper's repulsion of separating pairs is left out: it does work, and
at the paper's lambda = 0.2 it raised the energy of a dam break by 5.4%
(docs/studies/2026-12-23-default-method.md).  The pair terms are equal and opposite (1/2 = m_j/(m_i + m_j) for equal
masses, the paper's 2V_j/(V_i + V_j) = 1), so the fluid's momentum is conserved.  The paper's
2 m_j/(m_i + m_j) is the elastic case e = 1; here e is ``numerics.restitution``, so that the
collision part only removes energy: an isolated pair's normal relative velocity becomes
(1 - k(1 + e)) u_n, its normal kinetic energy falls by (1 - k(1 + e))^2 <= 1 for k <= 1,
e <= 1.

Why not against walls: the wall is a fixed lattice, and the first fluid layer sits a little
closer than l0 to it under pressure, so a particle sliding along the wall "approaches" every
wall particle ahead of it (the pair direction is not the wall's normal) and the collision
brakes the flow like a friction.  Measured (lobovsky_2014, 10 mm): sensor-1 impact +9.0% late
with the DPC against walls too, +4.3% with walls left to the fixed-distance model (Koshizuka's
model alone: +5.3%).
"""
import taichi as ti

from .. import backend
from ..mps.weights import weight
from ..state import FLUID, M_FLUID

ETA_RATIO = 0.1


@ti.func
def normal_impulse(state: ti.template(), i, j, n, strength):
    """(du_i, u_n) of a collision along n = (r_j - r_i)/|r_j - r_i|: u_n = (u_i - u_j) . n, and
    du_i = -strength m_j/(m_i + m_j) u_n n when the pair approaches (u_n > 0), else 0;
    m_j/(m_i + m_j) = 1/2 between fluid particles, 1 against a wall or dummy (immovable).
    Koshizuka's model is strength 1 + e; the dynamic model k_ij (1 + e)."""
    approach = (state.v[i] - state.v[j]).dot(n)
    du = ti.Vector.zero(float, n.n)
    if approach > 0.0:
        share = 0.5 if state.kind[j] == FLUID else 1.0
        du = -strength * share * approach * n
    return du, approach


@ti.data_oriented
class DynamicCollision(backend.FieldOwner):
    def __init__(self, state, nb, p):
        self.state, self.nb = state, nb
        self.dim, self.capacity = state.dim, state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.serial_small = backend.serial_loops(state.capacity)
        self.l0 = p.l0
        self.e = p.restitution
        self.eta2 = (ETA_RATIO * p.l0) ** 2
        fb = self._open_fields()
        self.du = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.du)
        self._close_fields()

    def _body(self):
        l0 = self.l0
        e = self.e
        eta2 = self.eta2

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if r < l0:
                n = rij / r
                # w(l0/2) = l0/(l0/2) - 1 = 1, so chi = sqrt(w(r))
                chi = ti.sqrt(weight(ti.max(r, ti.sqrt(eta2)), l0))
                k = chi if r >= 0.5 * l0 else 1.0
                du, _approach = normal_impulse(self.state, i, j, n, k * (1.0 + e))
                acc.du += du
        return body

    @ti.kernel
    def compute(self):
        self._compute()

    @ti.func
    def _compute(self):
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            du = ti.Vector.zero(float, self.dim)
            if self.state.kind[i] == FLUID:
                acc = ti.Struct(du=ti.Vector.zero(float, self.dim))
                self.nb.for_each_neighbour(i, self.state.x[i], self.l0, M_FLUID, ti.static(self._body()), acc)
                du = acc.du
            self.du[i] = du

    @ti.kernel
    def apply(self, dt: float):
        self._apply(dt)

    @ti.func
    def _apply(self, dt):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                self.state.v[i] += self.du[i]
                self.state.x[i] += dt * self.du[i]

    @ti.kernel
    def collide(self, dt: float):
        """compute then apply, in one launch."""
        self._compute()
        self._apply(dt)
