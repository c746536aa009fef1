"""The work a moving boundary does on the fluid, kept on the device with a step's undo.

Shared by :class:`~.moving.MovingSolids` (moving walls) and :class:`~.frame.FrameForce` (a moving
frame's inertial forces): each gives its step's work as the ``ti.func`` ``_step_work(dt)``, and
:meth:`WorkBook.book_work` adds it after saving the total in ``work_before``, so that an undone
step takes it back.
"""
import taichi as ti


class WorkBook:
    """Mixin of a data-oriented field owner: ``work`` W (J; per metre in 2D) and its undo."""

    def _place_work(self, fb):
        self.work = ti.field(float)
        self.work_before = ti.field(float)
        fb.place(self.work, self.work_before)

    @ti.kernel
    def book_work(self, dt: float):
        """W += the step's work (``_step_work``), summed in one serial task (deterministic)."""
        self.work_before[None] = self.work[None]
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.work[None] += self._step_work(dt)

    @ti.kernel
    def undo_work(self):
        self.work[None] = self.work_before[None]

    def work_done(self) -> float:
        """W: the work done on the fluid since the start."""
        return float(self.work[None])

    def set_work(self, w: float):
        """Continue from a checkpoint's W."""
        self.work[None] = float(w)
        self.work_before[None] = float(w)
