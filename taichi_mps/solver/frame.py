"""The tank-fixed view of a moving tank: its motion as body forces on the fluid, the tank at rest.

In the frame of a solid moving by :mod:`.motion` (pivot c, displacement d(t), rotation R(t)
about a fixed axis, angular velocity Omega = theta' k), a fluid particle at r = x - c moving at
u (both in that frame) accelerates as

    a = R^T g - R^T d'' - Omega' x r - 2 Omega x u - Omega x (Omega x r) + (pressure, viscosity)

(e.g. Landau & Lifshitz, *Mechanics*, §39; Faltinsen & Timokha 2009, *Sloshing*): gravity
turned into the frame, the frame's acceleration, and the Euler, Coriolis and centrifugal terms.
:meth:`FrameForce.set` evaluates d'', R, Omega and Omega' at a step's midpoint (central
differences of the motion's own velocities); the explicit stage adds the terms to gravity.

Energy: the budget keeps the world's fixed gravity in E_p, so everything else the body force
does is work, W += dt sum_i m (R^T g - g - R^T d'' - Omega' x r - Omega x (Omega x r)) . u_i
(the Coriolis term does none), and E - E0 - W <= 0 is the check, as with moving walls.
"""
import numpy as np
import taichi as ti

from .. import backend
from ..state import FLUID
from .moving import omega_cross
from .work import WorkBook


@ti.data_oriented
class FrameForce(backend.FieldOwner, WorkBook):
    def __init__(self, state, motion, gravity, mass):
        self.state = state
        self.motion = motion
        self.dim = state.dim
        self.capacity = state.capacity
        self.g = np.asarray(gravity, np.float64)
        self.mass = float(mass)
        fb = self._open_fields()
        self.accel = ti.Vector.field(self.dim, float)     # R^T g - R^T d''
        self.omega = ti.Vector.field(3, float)
        self.alpha = ti.Vector.field(3, float)
        self.pivot = ti.Vector.field(self.dim, float)
        self.g_fixed = ti.Vector.field(self.dim, float)
        fb.place(self.accel, self.omega, self.alpha, self.pivot, self.g_fixed)
        self._place_work(fb)
        self._close_fields()
        self.pivot[None] = [float(c) for c in motion.pivot]
        self.g_fixed[None] = [float(c) for c in self.g]

    def rates(self, t: float):
        """(d'', Omega, Omega', R) of the motion at ``t``."""
        dd, al = self.motion.acceleration(t)
        ps = self.motion.pose(t)
        return dd, ps.omega, al, ps.R

    @ti.kernel
    def _set(self, v: ti.types.ndarray()):
        for _ in range(1):
            self.accel[None] = ti.Vector([v[a] for a in ti.static(range(self.dim))], dt=float)
            self.omega[None] = ti.Vector([v[3 + a] for a in ti.static(range(3))], dt=float)
            self.alpha[None] = ti.Vector([v[6 + a] for a in ti.static(range(3))], dt=float)

    def set(self, t: float):
        """The frame's terms at time ``t`` (the step's midpoint)."""
        dd, om, al, R = self.rates(t)
        v = np.zeros(9)
        v[:self.dim] = R.T @ (self.g - dd)
        v[3:6] = om
        v[6:9] = al
        self._set(v.astype(backend.np_real()))

    @ti.func
    def inertial(self, x, u):
        """The body force per unit mass at x, u, gravity included (the module's equation)."""
        r = x - self.pivot[None]
        om = self.omega[None]
        return (self.accel[None] - omega_cross(self.alpha[None], r) - 2.0 * omega_cross(om, u)
                - omega_cross(om, omega_cross(om, r)))

    @ti.func
    def _step_work(self, dt):
        """dt sum_i m (f_i - g - Coriolis) . u_i over the fluid."""
        w = 0.0
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                x, u = self.state.x[i], self.state.v[i]
                f = self.inertial(x, u) + 2.0 * omega_cross(self.omega[None], u) - self.g_fixed[None]
                w += f.dot(u)
        return self.mass * dt * w

