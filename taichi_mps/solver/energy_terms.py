"""Where a flow's mechanical energy goes: the change of E over each term of the step.

With m = rho l0^d the mass of a particle and the fluid's energy (removed particles frozen and
included, as the health check sums it, :class:`~.health.HealthCheck`)

    E = sum_i m (1/2 |u_i|^2 - g . x_i),

one step's change E(end) - E(start) is split over the terms that move the fluid, in the
step's order (:data:`~.simulation.TERMS`): dE_term = E(after the term) - E(before it).

* ``gravity_viscosity`` -- the explicit step u* = u + dt (nu lap u + g), r* = r + dt u*: the
  viscous work plus the time integration's own error, -1/2 m |g|^2 dt^2 per particle with
  this (symplectic Euler) update;
* ``collision`` -- the wall (and, with ``collision_model = "koshizuka"``, fluid) collision:
  an inelastic normal impulse and its position update;
* ``pressure`` -- the pressure force and the position correction r = r* + dt u';
* ``fluid_collision`` -- the dynamic collision between fluid pairs (:mod:`.collision`);
* ``shifting`` -- the potential energy of the shift (:mod:`.shifting`), with the velocity
  correction it makes.

The sum over terms is E(end) - E(start) exactly (each difference is of the same sum).  A step
undone and taken again (a retry at a smaller dt) counts once, as its last attempt.  Each term
costs one reduction over the fluid: a diagnostic, not part of a normal run.
"""
import numpy as np

from .simulation import TERMS


class EnergyTerms:
    """Attach to a :class:`~.simulation.Simulation` (its observer hook) and record every
    step's energy change per term."""

    def __init__(self, sim):
        self.sim = sim
        self.steps = {}          # step number -> (time, dt, {term: dE})
        self._start = None
        sim.add_observer(self)

    def __call__(self, sim, phase):
        if phase == "grid" and self._start is None:
            self._start = self._prev = sim.health.energy_change()
            self._terms = {}
        elif phase in TERMS:
            e = sim.health.energy_change()
            self._terms[phase] = e - self._prev
            self._prev = e
        elif phase == "step":
            # a retried step has the same number: its last attempt replaces the undone one
            self.steps[sim.steps] = (sim.time, sim.last.dt, self._terms)
            self._start = None

    def detach(self):
        self.sim.remove_observer(self)

    def totals(self) -> dict:
        """{term: sum of dE over the recorded steps} for the terms the method runs."""
        out = {}
        for _, _, terms in self.steps.values():
            for k, v in terms.items():
                out[k] = out.get(k, 0.0) + v
        return {k: out[k] for k in TERMS if k in out}

    def series(self):
        """(time (n,), {term: cumulative dE (n,)}) over the recorded steps, in step order."""
        keys = sorted(self.steps)
        t = np.array([self.steps[k][0] for k in keys])
        names = [k for k in TERMS if any(k in self.steps[s][2] for s in keys)]
        return t, {n: np.cumsum([self.steps[s][2].get(n, 0.0) for s in keys]) for n in names}
