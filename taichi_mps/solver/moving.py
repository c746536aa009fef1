"""Solids in prescribed rigid motion, on the device: their particles placed at each step's end
pose, and the work they do on the fluid.

Each moving solid's wall and dummy particles are placed, from the positions where the scene
built them, at the pose of :mod:`.motion` for the time the step ends at,

    x_j = c + d + R (x_ref,j - c),   u_j = d' + omega x (x_j - c - d),

after the explicit stage and before the number density (Koshizuka & Oka 1996's moving walls:
the PPE then holds the fluid incompressible against the walls where they will be, and every
term that reads a wall's velocity -- viscosity, collision, the divergence source -- reads
the solid's).  The viscous term of a step reads the walls where the step began.

Work on the fluid (what :mod:`.reaction` books is what each solid particle received from the
fluid, J_j, over the step; the fluid received -J_j while j moved by Delta x_j):

    W += - sum_j (J_j / dt) . Delta x_j,

so that a run with moving solids keeps the energy check as E - E(0) - W <= 0 (a flow can only
lose what it was given).  Needs the reaction booked (a moving solid is a named one).
"""
import numpy as np
import taichi as ti

from .. import backend
from .motion import box_corners
from .work import WorkBook


@ti.func
def omega_cross(w, r):
    """w x r for the angular velocity w (3) and r of the state's dimension (2D: w_z (-r_y, r_x))."""
    out = ti.Vector.zero(float, r.n)
    if ti.static(r.n == 2):
        out = w[2] * ti.Vector([-r[1], r[0]])
    else:
        out = ti.Vector([w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]])
    return out


@ti.data_oriented
class MovingSolids(backend.FieldOwner, WorkBook):
    """``solids``: list of (particle ids (numpy), :class:`~.motion.Motion`) in the state's
    numbering; ``before``: the undo buffer (the step's start positions); ``reaction``: the
    step's impulses."""

    def __init__(self, state, solids, before, reaction):
        self.state = state
        self.before = before
        self.reaction = reaction
        self.dim = state.dim
        self.motions = [m for _, m in solids]
        ids = [np.asarray(i, np.int64) for i, _ in solids]
        self.offsets = np.cumsum([0] + [len(i) for i in ids]).tolist()
        self.serial_cheap = backend.serial_cheap_loops()
        fb = self._open_fields()
        self.ids = ti.field(ti.i32)
        self.x_ref = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, max(self.offsets[-1], 1)).place(self.ids, self.x_ref)
        # the solids' current frames (pivot displacement and rotation), for the leak check
        self.frame_d = ti.Vector.field(self.dim, float)
        self.frame_R = ti.Matrix.field(self.dim, self.dim, float)
        self.pivot = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, max(len(solids), 1)).place(self.frame_d, self.frame_R, self.pivot)
        self._place_work(fb)
        self._close_fields()
        x_built = state.x.to_numpy()
        if self.offsets[-1]:
            all_ids = np.concatenate(ids)
            self.ids.from_numpy(all_ids.astype(np.int32))
            self.x_ref.from_numpy(x_built[all_ids].astype(backend.np_real()))
        eye = np.zeros((max(len(solids), 1), self.dim, self.dim))
        eye[:] = np.eye(self.dim)
        self.frame_R.from_numpy(eye.astype(backend.np_real()))
        # each solid's box as built: its fastest particle is at one of the corners
        self.corners = [box_corners(x_built[i] if len(i) else np.zeros((1, self.dim))) for i in ids]
        piv = np.zeros((max(len(solids), 1), self.dim))
        for k, m in enumerate(self.motions):
            piv[k] = m.pivot
        self.pivot.from_numpy(piv.astype(backend.np_real()))

    def max_speed(self, t: float) -> float:
        """The largest speed of a moving solid's particle at time ``t`` (host side, no launch)."""
        best = 0.0
        for m, corners in zip(self.motions, self.corners):
            _, u = m.place(corners, t)
            best = max(best, float(np.sqrt((u * u).sum(1)).max()))
        return best

    @ti.kernel
    def _place(self, k: ti.i32, lo: ti.i32, hi: ti.i32, pose: ti.types.ndarray()):
        # pose: d (3), R (3 x 3, row-major), u (3), omega (3); the leading dim entries used
        dim = ti.static(self.dim)
        c = self.pivot[k]
        dd = ti.Vector([pose[a] for a in ti.static(range(dim))], dt=float)
        uu = ti.Vector([pose[12 + a] for a in ti.static(range(dim))], dt=float)
        om = ti.Vector([pose[15 + a] for a in ti.static(range(3))], dt=float)
        RR = ti.Matrix([[pose[3 + 3 * a + b] for b in ti.static(range(dim))] for a in ti.static(range(dim))],
                       dt=float)
        self.frame_d[k] = dd
        self.frame_R[k] = RR
        ti.loop_config(serialize=self.serial_cheap)
        for s in range(lo, hi):
            j = self.ids[s]
            rel = RR @ (self.x_ref[s] - c)
            self.state.x[j] = c + dd + rel
            self.state.v[j] = uu + omega_cross(om, rel)

    def place(self, t: float):
        """Every moving solid at its pose at time ``t``."""
        for k, m in enumerate(self.motions):
            ps = m.pose(t)
            pose = np.zeros(18)
            pose[:self.dim] = ps.d
            R = np.eye(3)
            R[:self.dim, :self.dim] = ps.R
            pose[3:12] = R.ravel()
            pose[12:12 + self.dim] = ps.u
            pose[15:18] = ps.omega
            self._place(k, self.offsets[k], self.offsets[k + 1], pose.astype(backend.np_real()))

    @ti.func
    def _step_work(self, dt):
        """-sum_j (J_j / dt) . (x_j - x_j at the step's start), over the moving particles."""
        w = 0.0
        for s in range(self.offsets[-1]):
            j = self.ids[s]
            w -= self.reaction.step[j].dot(self.state.x[j] - self.before.x[j])
        return w / dt

    @ti.func
    def to_frame(self, k, x):
        """``x`` in the frame solid ``k`` was built in: c + R^T (x - c - d)."""
        return self.pivot[k] + self.frame_R[k].transpose() @ (x - self.pivot[k] - self.frame_d[k])
