"""The momentum the fluid exchanges with the solids, booked by the step that exchanges it.

A load on a solid is the exact reaction of what the fluid received from it.  Every term of
the step that couples a fluid particle i to a wall or dummy particle j is a sum over such
pairs, so the kernel that applies it to the fluid also gathers, at each wall and dummy
particle j and from the same state, minus what each fluid neighbour received from j:

* viscosity (eq. (2), :meth:`StepKernels.explicit <taichi_mps.solver.step.StepKernels.explicit>`):
  fluid i receives m nu 2d/(lambda n0) (u_j - u_i) w_ij dt from j;
* the wall collision (Koshizuka's model below alpha l0, :meth:`StepKernels.collision`): fluid i
  receives m du_ij, du_ij = -(1 + e) max(0, (u_i - u_j) . n_ij) n_ij;
* the pressure force (eqs. (1)/(17), :meth:`StepKernels.correct`): fluid i receives
  -V0 T_ij dt from wall particle j -- for the adjoint and CMPS forms their whole pair term,
  for the standard and corrected forms the pair part of absolute pressures
  T_ij = (p_i + p_j) M_i r_ij w_ij / (n0 |r_ij|^2) with the M_i the step used
  (:func:`~taichi_mps.mps.operators.pressure_pair_term`).  Their non-pair part
  (p_i + p-hat_i) S_i belongs to no pair (p-hat is a gauge: booking it per pair would take
  the absolute pressure out of every wall load) and stays with the fluid.

Hence, to round-off and whatever the pressure field,

    sum over solids of (impulse received) + (impulse the fluid received from solids) = 0,

and with a pressure force whose fluid pairs cancel (``symmetric``, ``adjoint``) the fluid's
momentum obeys P(t) - P(0) = M g t - sum over solids of the impulse (removals aside).  The
default's corrected force does not cancel between fluid pairs (M_i differs from M_j, and its
non-pair part); the difference is the fluid's internal residual, which the run reports beside
the loads (:class:`~taichi_mps.scene.loads.MomentumBalance`).

m = rho l0^d, V0 = l0^d.  Each wall or dummy particle sums over its own fluid neighbours in
the neighbour list's fixed order (no atomics), so the impulses are bitwise reproducible.
The step's impulse is kept apart until the next step starts (or :meth:`take` reads it), so
that an undone step books nothing.
"""
import taichi as ti

from .. import backend
from ..state import DUMMY, WALL


@ti.data_oriented
class Reaction(backend.FieldOwner):
    """``impulse``: per wall and dummy particle, what it received from the fluid since the
    last :meth:`take` (N s; per metre of depth in 2D); ``step``: the current step's part."""

    def __init__(self, state, p):
        self.state = state
        self.dim = state.dim
        self.capacity = state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.mass = p.rho * p.l0 ** p.dim
        self.volume = p.l0 ** p.dim
        fb = self._open_fields()
        self.impulse = ti.Vector.field(self.dim, float)
        self.step = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.impulse, self.step)
        self._close_fields()

    @ti.func
    def is_solid(self, j):
        k = self.state.kind[j]
        return k == WALL or k == DUMMY

    @ti.kernel
    def commit(self):
        """Add the last (accepted) step's impulse to the interval's."""
        ti.loop_config(serialize=self.serial_cheap)
        for j in range(self.capacity):
            if self.is_solid(j):
                self.impulse[j] += self.step[j]
            self.step[j] = ti.Vector.zero(float, self.dim)

    @ti.kernel
    def discard(self):
        """Forget the last step's impulse (the step was undone)."""
        ti.loop_config(serialize=self.serial_cheap)
        for j in range(self.capacity):
            self.step[j] = ti.Vector.zero(float, self.dim)

    @ti.kernel
    def _clear(self):
        ti.loop_config(serialize=self.serial_cheap)
        for j in range(self.capacity):
            self.impulse[j] = ti.Vector.zero(float, self.dim)

    def take(self):
        """The impulse per particle since the last call, (capacity, dim) numpy; starts the next
        interval."""
        self.commit()
        out = self.impulse.to_numpy()
        self._clear()
        return out

    def load(self, impulse):
        """Continue an interval from a checkpoint's ``impulse`` (capacity, dim)."""
        self.discard()
        self.impulse.from_numpy(impulse.astype(backend.np_real()))
