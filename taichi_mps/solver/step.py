"""The semi-implicit MPS step, one physical term per kernel (Koshizuka & Oka 1996; Iribe &
Nakaza §2(2)).  The :class:`~taichi_mps.solver.simulation.Simulation` calls them in order:

1. :meth:`StepKernels.explicit`   eqs. (6), (7): u* = u + dt (nu lap u + g), r* = r + dt u*
2. :meth:`StepKernels.collision`  Koshizuka's collision model below alpha*l0 (against walls
   and dummies only with ``numerics.collision_model = "dynamic"``)
3. :meth:`StepKernels.number_density`   n*_i at r* (eq. (4)), every kind present
4. PPE (:mod:`pressure`) and its solve (:mod:`linalg`)
5. :meth:`StepKernels.correct`    p = max(p, 0) (``clamp_negative``), then eqs. (9), (10):
   u' = -dt/rho grad p, u = u* + u', r = r* + dt u'
6. the dynamic particle collision (:mod:`.collision`), with ``collision_model = "dynamic"``
7. the sponge zones' damping (:mod:`.sponge`), where a scene has them
8. particle shifting (:mod:`.shifting`), when ``numerics.shifting`` is on

Only FLUID particles move here.  Walls and dummies are fixed (zero velocity, no-slip), or, for
a solid in prescribed motion, placed by :mod:`.moving` at the end of stage 1 with the solid's
velocity, which viscosity, collision and the PPE source then read.  With a
:class:`~.reaction.Reaction`, the kernels that couple the fluid to walls and dummies also book,
from the same state, the reaction of every pair term at the wall or dummy particle
(:mod:`.reaction`).
"""
import taichi as ti

from .. import backend
from ..mps import operators
from ..mps.weights import weight
from ..state import FLUID, M_ALL, M_DUMMY, M_FLUID, M_SOLVE, M_WALL, REMOVED, WALL
from .collision import normal_impulse


@ti.data_oriented
class StepKernels(backend.FieldOwner):
    def __init__(self, state, nb, p, reaction=None, frame=None):
        """``nb`` -- the Verlet list, or the grid itself -- serves every neighbour loop;
        its radius covers every one used here.  ``reaction``: a :class:`~.reaction.Reaction`
        to book the solids' loads in (none: not booked).  ``frame``: a
        :class:`~.frame.FrameForce` whose inertial forces replace gravity (the tank-fixed view)."""
        self.state = state
        self.frame = frame
        self.has_frame = frame is not None
        self.reaction = reaction
        self.serial_cheap = backend.serial_cheap_loops()
        self.serial_small = backend.serial_loops(state.capacity)
        self.clamp = p.clamp_negative
        self.track = reaction is not None
        self.nb = nb
        self.dim = state.dim
        self.capacity = state.capacity
        self.nu = p.nu
        self.rho = p.rho
        self.gravity = ti.Vector(list(p.gravity))
        self.re_nd = p.re_nd
        self.re_grad = p.re_grad
        self.re_lap = p.re_lap
        self.n0_lap = p.n0_lap
        self.lam_lap = p.lam_lap
        self.n0_grad = p.n0_grad
        self.guard = p.guard
        self.force_support = p.force_support
        self.corrected_force = p.pressure_gradient == "corrected"
        self.symmetric_force = p.pressure_gradient == "symmetric"
        self.adjoint_force = p.pressure_gradient == "adjoint"
        self.adjoint_corrected = p.source_gradient == "corrected"
        self.coll_dist = p.collision_ratio * p.l0
        # the pair pass's partners: walls and dummies, and fluid ones unless the dynamic model
        # (solver/collision.py) collides fluid pairs, after the correction
        self.coll_mask = (M_FLUID if p.collision_model == "koshizuka" else 0) | M_WALL | M_DUMMY
        self.restitution = p.restitution
        fb = self._open_fields()
        self.acc = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.acc)
        if self.symmetric_force:
            self.p_hat = ti.field(float)
            fb.dense(ti.i, self.capacity).place(self.p_hat)
        if self.adjoint_force:
            self.minv = ti.Matrix.field(self.dim, self.dim, float)
            fb.dense(ti.i, self.capacity).place(self.minv)
        self.plain_force = not (self.symmetric_force or self.adjoint_force)
        if self.track and self.plain_force:
            # each fluid particle's M_i, for the pair terms it exchanges with the walls
            self.force_m = ti.Matrix.field(self.dim, self.dim, float)
            fb.dense(ti.i, self.capacity).place(self.force_m)
        self.vmax = ti.field(float)
        fb.place(self.vmax)
        self._close_fields()

    @ti.kernel
    def explicit(self, dt: float):
        """u* = u + dt (nu lap u + g); r* = r + dt u*  (viscosity over every kind: no-slip); in a
        moving frame g is the frame's body force (:mod:`.frame`)."""
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                a = ti.Vector(self.gravity)
                if ti.static(self.has_frame):
                    a = self.frame.inertial(self.state.x[i], self.state.v[i])
                if ti.static(self.nu > 0.0):
                    a += self.nu * operators.laplacian(self.nb, i, self.state.v, self.re_lap,
                                                       self.n0_lap, self.lam_lap, M_ALL)
                self.acc[i] = a
        if ti.static(self.track and self.nu > 0.0):
            # the reaction of the viscous pair terms: m nu 2d/(lambda n0) (u_i - u_j) w_ij dt
            ti.loop_config(serialize=self.serial_small)
            for j in range(self.capacity):
                if self.reaction.is_solid(j):
                    lap = operators.laplacian(self.nb, j, self.state.v, self.re_lap, self.n0_lap, self.lam_lap,
                                              M_FLUID)
                    self.reaction.step[j] += (dt * self.reaction.mass * self.nu) * lap
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                self.state.v[i] += dt * self.acc[i]
                self.state.x[i] += dt * self.state.v[i]

    def _collision_body(self):
        dist = self.coll_dist
        e = self.restitution

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if r < dist:
                # share m_j / (m_i + m_j) of the normal impulse: 1/2 between equal fluid masses;
                # 1 against a wall or dummy, which is immovable (infinite mass), so a particle
                # hitting a wall reverses with restitution e as it would off a plane
                du, _ = normal_impulse(self.state, i, j, rij / r, 1.0 + e)
                acc.dv += du
        return body

    @ti.func
    def _pair_collision(self):
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            dv = ti.Vector.zero(float, self.dim)
            if self.state.kind[i] == FLUID:
                acc = ti.Struct(dv=ti.Vector.zero(float, self.dim))
                self.nb.for_each_neighbour(i, self.state.x[i], self.coll_dist, self.coll_mask,
                                           ti.static(self._collision_body()), acc)
                dv = acc.dv
            self.acc[i] = dv

    def _collision_reaction_body(self):
        dist = self.coll_dist
        e = self.restitution
        m = self.reaction.mass if self.track else 0.0

        @ti.func
        def body(j, i, rji, r, acc: ti.template()):
            if r < dist:
                # fluid i's impulse from j, as _collision_body computes it (n_ij = -r_ji / r)
                du, _ = normal_impulse(self.state, i, j, -rji / r, 1.0 + e)
                acc.J -= m * du
        return body

    @ti.func
    def _collision_reaction(self):
        ti.loop_config(serialize=self.serial_small)
        for j in range(self.capacity):
            if self.reaction.is_solid(j):
                acc = ti.Struct(J=ti.Vector.zero(float, self.dim))
                self.nb.for_each_neighbour(j, self.state.x[j], self.coll_dist, M_FLUID,
                                           ti.static(self._collision_reaction_body()), acc)
                self.reaction.step[j] += acc.J

    @ti.func
    def _apply_collision(self, dt):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                self.state.v[i] += self.acc[i]
                self.state.x[i] += dt * self.acc[i]

    @ti.kernel
    def collision(self, dt: float):
        """Koshizuka's collision model: pairs closer than alpha*l0 that approach exchange
        normal momentum with restitution e (velocities from the pre-collision state):

            dv_i = -sum_j m_j/(m_i + m_j) (1 + e) max(0, (u_i - u_j) . n_ij) n_ij,  n_ij = (r_j - r_i)/|r_j - r_i|

        with m_j/(m_i + m_j) = 1/2 for fluid neighbours and 1 for walls (fixed, infinite mass)."""
        self._pair_collision()
        if ti.static(self.track):
            self._collision_reaction()
        self._apply_collision(dt)

    @ti.kernel
    def number_density(self):
        """n*_i (eq. (4)) over every kind present; dummies only need it as neighbours."""
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            k = self.state.kind[i]
            nd = 0.0
            if k != REMOVED:
                nd = operators.number_density(self.nb, i, self.re_nd, M_ALL)
            self.state.n[i] = nd

    @ti.func
    def _clamp_negative(self):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            self.state.p[i] = ti.max(self.state.p[i], 0.0)

    @ti.kernel
    def correct(self, dt: float):
        """u' = -dt/rho grad p (standard eq. (1), corrected eq. (17), both with p-hat, the
        antisymmetric CMPS form, or minus the adjoint of the source's divergence); u = u* + u';
        r = r* + dt u'.  With ``clamp_negative``, p = max(p, 0) first."""
        if ti.static(self.clamp):
            self._clamp_negative()
        self._pressure_acceleration()
        if ti.static(self.track):
            self._book_pressure(dt * self.reaction.volume)
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                du = dt * self.acc[i]
                self.state.v[i] += du
                self.state.x[i] += dt * du

    @ti.kernel
    def pressure_reaction_now(self):
        """The pressure force the fluid exerts on every wall particle in the current state, as
        the next correction would book it per unit time, into ``reaction.step`` (nothing moves;
        the reaction must hold no step's impulse)."""
        self._pressure_acceleration()
        self._book_pressure(self.reaction.volume)

    @ti.func
    def _pressure_acceleration(self):
        """acc = -grad p / rho over the fluid (with what the reaction's booking needs)."""
        if ti.static(self.symmetric_force):
            ti.loop_config(serialize=self.serial_small)
            for i in range(self.capacity):
                ph = 0.0
                k = self.state.kind[i]
                if k == FLUID or k == WALL:
                    ph = operators.neighbourhood_min(self.nb, i, self.state.p, self.re_grad, M_SOLVE)
                self.p_hat[i] = ph
        if ti.static(self.adjoint_force):
            ti.loop_config(serialize=self.serial_small)
            for i in range(self.capacity):
                k = self.state.kind[i]
                m = ti.Matrix.zero(float, self.dim, self.dim)
                if k == FLUID or k == WALL:
                    m = operators.divergence_matrix(self.nb, i, self.re_grad, self.n0_grad, M_SOLVE,
                                                    self.adjoint_corrected, self.guard)
                self.minv[i] = m
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            a = ti.Vector.zero(float, self.dim)
            if self.state.kind[i] == FLUID:
                g = ti.Vector.zero(float, self.dim)
                if ti.static(self.adjoint_force):
                    g = operators.pressure_gradient_adjoint(self.nb, i, self.state.p, self.minv, self.re_grad,
                                                            self.n0_grad, M_SOLVE)
                elif ti.static(self.symmetric_force):
                    g = operators.pressure_gradient_symmetric(self.nb, i, self.state.p, self.p_hat, self.re_grad,
                                                              self.n0_grad, M_SOLVE)
                elif ti.static(self.track):
                    g, M = operators.pressure_gradient_terms(self.nb, i, self.state.p, self.re_grad,
                                                             self.n0_grad, M_SOLVE, self.corrected_force, self.guard,
                                                             self.force_support)
                    self.force_m[i] = M
                else:
                    g = operators.pressure_gradient(self.nb, i, self.state.p, self.re_grad, self.n0_grad,
                                                    M_SOLVE, self.corrected_force, self.guard, self.force_support)
                a = -g / self.rho
            self.acc[i] = a

    @ti.func
    def _book_pressure(self, scale):
        """reaction.step_j += scale sum_i (what fluid i's gradient takes from wall particle j)."""
        ti.loop_config(serialize=self.serial_small)
        for j in range(self.capacity):
            if self.state.kind[j] == WALL:
                acc = ti.Struct(g=ti.Vector.zero(float, self.dim))
                self.nb.for_each_neighbour(j, self.state.x[j], self.re_grad, M_FLUID,
                                           ti.static(self._pressure_reaction_body()), acc)
                self.reaction.step[j] += scale * acc.g

    def _pressure_reaction_body(self):
        """What fluid i's pressure gradient takes from wall particle j, gathered at j: the whole
        pair term of the adjoint and CMPS forms (their fluid pairs cancel); for the standard and
        corrected forms (p-hat_i, M_i) the pair part T_ij of absolute pressures
        (:func:`~taichi_mps.mps.operators.pressure_pair_term`).  The rest of i's gradient, its
        non-pair part (p_i + p-hat_i) S_i, depends on i's whole neighbourhood and is no pair's:
        p-hat is a gauge, so that booking it term by term would take the absolute pressure out
        of every wall load; it stays in the fluid's internal residual (:mod:`.reaction`)."""
        p = self.state.p
        re = self.re_grad
        n0 = self.n0_grad
        d = self.dim

        @ti.func
        def body(j, i, rji, r, acc: ti.template()):
            rij = -rji
            if ti.static(self.adjoint_force):
                acc.g += (weight(r, re) / (n0 * r * r)) * ((p[i] * self.minv[i] + p[j] * self.minv[j]) @ rij)
            elif ti.static(self.symmetric_force):
                acc.g += (d / n0) * ((p[i] + p[j]) - (self.p_hat[i] + self.p_hat[j])) * (weight(r, re) / (r * r)) * rij
            else:
                acc.g += operators.pressure_pair_term(self.force_m[i], p[i], p[j], rij, r, re, n0)
        return body

    @ti.kernel
    def max_speed(self) -> float:
        self.vmax[None] = 0.0
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                ti.atomic_max(self.vmax[None], self.state.v[i].norm())
        return self.vmax[None]
