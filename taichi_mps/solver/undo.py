"""The undo buffer: a device copy of the particle state at the start of a step.

A step that breaks a health limit is undone from it (and retried at a smaller dt, or
reported with the last good state intact); the health check reads the displacement of the
step from it.  Owned by :class:`~taichi_mps.solver.simulation.Simulation`.
"""
import taichi as ti

from .. import backend


@ti.data_oriented
class StateBuffer(backend.FieldOwner):
    def __init__(self, state):
        self.state = state
        self.capacity = state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        fb = self._open_fields()
        self.x = ti.Vector.field(state.dim, float)
        self.v = ti.Vector.field(state.dim, float)
        self.p = ti.field(float)
        self.kind = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.x, self.v, self.p, self.kind)
        self._close_fields()

    @ti.kernel
    def save(self):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            self.x[i] = self.state.x[i]
            self.v[i] = self.state.v[i]
            self.p[i] = self.state.p[i]
            self.kind[i] = self.state.kind[i]

    @ti.kernel
    def restore(self):
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            self.state.x[i] = self.x[i]
            self.state.v[i] = self.v[i]
            self.state.p[i] = self.p[i]
            self.state.kind[i] = self.kind[i]
