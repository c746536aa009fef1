"""Time stepping: the one loop that advances a simulation, used by
:meth:`Simulation.run <taichi_mps.solver.simulation.Simulation.run>` and by the
application's run loop alike.

One :meth:`TimeStepper.advance` is one accepted step: choose dt (fixed, or adaptive with a
cap that grows back by 1.2x a step after a retry), step, and, with a
:class:`~taichi_mps.solver.health.HealthPolicy`, judge it: undo and retry at the dt the
policy asks for, or stop (keeping the last good state unless the policy says the state is
sound).  Without a policy every step is accepted as it is.
"""
import math
from dataclasses import dataclass, field
from typing import List

from .health import likely_fix


@dataclass
class Advance:
    """What one :meth:`TimeStepper.advance` did."""

    info: object = None            # the StepInfo of the accepted (or kept) step; None if none
    warnings: List[str] = field(default_factory=list)
    stopped: bool = False          # the run must stop (diverged)
    reason: str = ""
    kept: bool = False             # stopped with the step's state kept (write its outputs)


class TimeStepper:
    def __init__(self, sim, policy=None):
        self.sim = sim
        self.policy = policy
        self.dt_cap = math.inf     # after a retry, dt grows back to the chosen one by 1.2x a step
        self.grow = False

    def advance(self, end_time: float) -> Advance:
        sim = self.sim
        pol = self.policy
        out = Advance()
        retry_dt = None
        while True:
            if retry_dt is not None:
                dt = retry_dt
            else:
                chosen = sim.choose_dt()  # one max-speed reduction a step
                if self.grow:
                    self.dt_cap = self.dt_cap * 1.2 if self.dt_cap * 1.2 < chosen else math.inf
                dt = min(chosen, self.dt_cap)
            if pol is not None and pol.dt_collapsed(dt):
                out.stopped = True
                out.reason = pol.collapse_reason(dt, sim.max_speed(), sim.steps, sim.time)
                return out
            dt = min(dt, end_time - sim.time)
            info = sim.step(dt)
            out.info = info
            if pol is None:
                return out
            verdict = pol.judge(info, info.health, sim.removed, dt)
            out.warnings += [f"step {sim.steps}, t = {sim.time:.6g} s: {w}" for w in verdict.warnings]
            if verdict.action == "retry":
                sim.undo()
                retry_dt = verdict.dt
                continue
            if retry_dt is not None:
                self.dt_cap = retry_dt
            self.grow = retry_dt is None and self.dt_cap < math.inf
            if verdict.action == "stop":
                bad_step, bad_t = sim.steps, sim.time
                if verdict.undo:
                    sim.undo()  # keep the last good state
                    out.info = None
                else:
                    out.kept = True
                out.stopped = True
                out.reason = (f"{verdict.reason} at step {bad_step} (t = {bad_t:.6g} s); "
                              f"likely fix: {likely_fix(verdict.reason)}")
            return out
