"""Health of a step, checked on the device, and the policies that act on it.

After every step one reduction kernel reports: non-finite positions, velocities or
pressures; the Courant number max|u| dt / l0; the largest displacement of a particle in the
step (in l0); fluid particles found inside a solid wall region (leaked through a wall:
removed and counted); and the change of the fluid's mechanical energy since the start,

    E(t) - E(0) = sum_i m (1/2 |u_i|^2 - g . (x_i - x_i(0))) - E_k(0),

over the particles the run started with, fluid or removed (a removed particle's x and u are
frozen: it keeps its energy), less the work W that solids in prescribed motion did on the fluid
(:mod:`.moving`: a flow can only lose what it was given), so that the energy check of :class:`HealthPolicy` sees every
step, not only the output rows.  Summing the change of each particle's potential energy, not
the energies themselves, keeps the sum accurate in f32 (the potential energy is 10-100 times
the changes the check looks for).  The :class:`~taichi_mps.solver.simulation.Simulation` keeps the
state at the start of each step on the device (:mod:`.undo`), so a bad step can be undone:
retried with a smaller dt (adaptive dt) or reported with the last good state intact.

:class:`HealthPolicy` applies the scene's ``[health]`` section
(:class:`~taichi_mps.solver.settings.Health`) to each step's report, and to the time step
the run is about to take (a collapsing adaptive dt means the flow has blown up).
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .. import backend
from ..state import FLUID, REMOVED


@dataclass
class HealthReport:
    nonfinite: int          # particles with a NaN/Inf position, velocity or pressure
    first_bad: int          # the lowest such particle id (-1: none)
    courant: float          # max |u| dt / l0 over fluid
    max_move: float         # largest displacement this step, in l0
    fastest: int            # the particle that moved most
    leaked: int             # fluid particles removed this step for being inside a wall
    vmax: float = 0.0       # max |u| over fluid
    energy_change: float = float("nan")  # E(t) - E(0) of the fluid, removed particles included


@ti.data_oriented
class HealthCheck(backend.FieldOwner):
    """``solids``: list of (outer_lo, outer_hi, hollow_lo, hollow_hi[, frame]) wall regions
    (hollow None for a solid box) -- a fluid particle in outer minus hollow has crossed a wall;
    ``frame``: the index of the moving solid in ``frames`` (:class:`~.moving.MovingSolids`) whose
    region it is, tested in that solid's frame (absent or -1: fixed).  ``before``: the undo
    buffer, holding the positions at the start of the step.  ``work``: objects whose
    ``work_done()`` the energy change reported leaves out, E - E(0) - W (the moving solids', the
    moving frame's)."""

    def __init__(self, state, before, l0, solids=(), frames=None, work=()):
        self.state = state
        self.before = before
        self.frames = frames
        self.work_sources = list(work)
        self.capacity = state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.dim = state.dim
        self.l0 = float(l0)
        self.solids = []
        big = 1e30
        for region in solids:
            olo, ohi, hlo, hhi = region[:4]
            frame = int(region[4]) if len(region) > 4 and region[4] is not None else -1
            if frame >= 0 and frames is None:
                raise ValueError("a moving solid's region needs the moving solids (frames)")
            hlo = np.full(self.dim, big) if hlo is None else np.maximum(np.asarray(hlo, float), -big)
            hhi = np.full(self.dim, -big) if hhi is None else np.minimum(np.asarray(hhi, float), big)
            self.solids.append(tuple(tuple(float(c) for c in v) for v in (olo, ohi, hlo, hhi)) + (frame,))
        fb = self._open_fields()
        self.nonfinite = ti.field(ti.i32)
        self.first_bad = ti.field(ti.i32)
        self.vmax = ti.field(float)
        self.move = ti.field(float)
        self.fastest = ti.field(ti.i32)
        self.leaked = ti.field(ti.i32)
        self.energy = ti.field(float)
        fb.place(self.nonfinite, self.first_bad, self.vmax, self.move, self.fastest, self.leaked, self.energy)
        self.x0 = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.x0)
        self._close_fields()
        self.mass = 0.0
        self.gravity = ti.Vector([0.0] * self.dim)
        self.n_start = 0
        self.ek0 = 0.0

    def track_energy(self, mass: float, gravity, x0, ek0: float):
        """Sum the energy change of the particles at ``x0`` (numpy (n, dim): the run's first n
        particles where it started, mass ``mass`` each, kinetic energy ``ek0`` then) every step."""
        self.mass = float(mass)
        self.gravity = ti.Vector([float(c) for c in gravity])
        self.n_start = len(x0)
        self.ek0 = float(ek0)
        full = self.x0.to_numpy()
        full[: len(x0)] = x0
        self.x0.from_numpy(full)

    @ti.func
    def _in_solid(self, xi):
        hit = False
        for b in ti.static(self.solids):
            inside_outer = True
            inside_hollow = True
            xl = xi
            if ti.static(b[4] >= 0):
                xl = self.frames.to_frame(b[4], xi)
            for k in ti.static(range(self.dim)):
                if not (xl[k] > b[0][k] and xl[k] < b[1][k]):
                    inside_outer = False
                if not (xl[k] > b[2][k] and xl[k] < b[3][k]):
                    inside_hollow = False
            if inside_outer and not inside_hollow:
                hit = True
        return hit

    @ti.kernel
    def _check(self):
        self.nonfinite[None] = 0
        self.first_bad[None] = self.capacity
        self.vmax[None] = 0.0
        self.move[None] = 0.0
        self.leaked[None] = 0
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            k = self.state.kind[i]
            if k != REMOVED:
                x = self.state.x[i]
                v = self.state.v[i]
                s = x.sum() + v.sum() + self.state.p[i]
                # NaN fails every comparison; Inf - Inf is NaN
                if not (s - s == 0.0):
                    ti.atomic_add(self.nonfinite[None], 1)
                    ti.atomic_min(self.first_bad[None], i)
                elif k == FLUID:
                    ti.atomic_max(self.vmax[None], v.norm())
                    ti.atomic_max(self.move[None], (x - self.before.x[i]).norm())
                    if ti.static(len(self.solids) > 0):
                        if self._in_solid(x):
                            self.state.kind[i] = REMOVED
                            ti.atomic_add(self.leaked[None], 1)
        self._energy_sum()
        # the particle that moved most (a second pass keeps the result deterministic)
        self.fastest[None] = -1
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                if (self.state.x[i] - self.before.x[i]).norm() == self.move[None]:
                    ti.atomic_max(self.fastest[None], i)

    @ti.func
    def _energy_sum(self):
        self.energy[None] = 0.0
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.n_start):
            k = self.state.kind[i]
            if k == FLUID or k == REMOVED:
                v = self.state.v[i]
                self.energy[None] += self.mass * (0.5 * v.dot(v) - self.gravity.dot(self.state.x[i] - self.x0[i]))

    @ti.kernel
    def _energy_now(self):
        self._energy_sum()

    def energy_change(self) -> float:
        """E(now) - E(0) of the fluid, removed particles included (the sum :meth:`check` makes),
        in the current state, between a step's terms too; NaN without :meth:`track_energy`."""
        if not self.n_start:
            return float("nan")
        self._energy_now()
        return float(self.energy[None]) - self.ek0 - self._work()

    def _work(self) -> float:
        return sum(w.work_done() for w in self.work_sources)

    def check(self, dt: float) -> HealthReport:
        self._check()
        bad = int(self.nonfinite[None])
        return HealthReport(
            nonfinite=bad, first_bad=int(self.first_bad[None]) if bad else -1,
            courant=float(self.vmax[None]) * dt / self.l0, max_move=float(self.move[None]) / self.l0,
            fastest=int(self.fastest[None]), leaked=int(self.leaked[None]), vmax=float(self.vmax[None]),
            energy_change=float(self.energy[None]) - self.ek0 - self._work() if self.n_start else float("nan"))


@dataclass
class Verdict:
    action: str            # "ok" | "retry" | "stop"
    reason: str = ""
    dt: float = 0.0        # the dt to retry with
    warnings: tuple = ()
    undo: bool = True      # stop: the step's state is bad, go back to the last good one


class HealthPolicy:
    """Applies the scene's ``[health]`` policies to one step's report.

    Defaults: non-finite values stop the run; a Courant number above the limit, with
    adaptive dt, undoes the step and retries it at half the dt (bounded), else stops; a
    displacement above ``max_move`` l0 does the same; ``cg_failures`` consecutive
    unconverged solves stop; losing more than ``lost_fraction`` of the fluid stops.
    """

    def __init__(self, cfg, adaptive: bool, n_fluid0: int, dt: float = 0.0, speed_scale: float = float("nan"),
                 energy_scale: float = float("nan"), energy_scale_name: str = ""):
        """``cfg``: a :class:`~taichi_mps.solver.settings.Health`; ``dt``: numerics.dt, the
        reference of the dt-collapse rule; ``speed_scale``: sqrt(2 g H) of the speed check
        (NaN: no check); ``energy_scale``: the energy the growth E - E(0) is a fraction of
        (:mod:`taichi_mps.scene.energy`; NaN: no check), ``energy_scale_name`` what that
        scale is, for the message."""
        self.cfg = cfg
        self.energy_scale = float(energy_scale)
        self.energy_scale_name = energy_scale_name
        self.dt0 = float(dt)
        self.speed_scale = float(speed_scale)
        self.adaptive = adaptive
        self.n_fluid0 = max(int(n_fluid0), 1)
        self.cg_streak = 0
        self.retries = 0
        self.warned = set()

    def judge_energy(self, change: float, time: float) -> Verdict:
        """The energy check, every step: the fluid's mechanical energy (removed particles
        included) may not rise above ``energy_growth_limit`` of the energy scale -- the energy it
        can release, or M g l0 where it can release none."""
        c = self.cfg
        if not (self.energy_scale == self.energy_scale and change == change):
            return Verdict("ok")
        g = change / self.energy_scale
        if g > c.energy_growth_limit:
            reason = (f"energy growth: the fluid's mechanical energy rose by {100 * g:.3g}% of "
                      f"{self.energy_scale_name} (limit {100 * c.energy_growth_limit:g}%) at t = {time:.6g} s")
            if c.energy == "stop":
                return Verdict("stop", reason, undo=False)
            if "energy growth" not in self.warned:
                self.warned.add("energy growth")
                return Verdict("ok", warnings=(reason,))
        return Verdict("ok")

    def dt_collapsed(self, dt: float) -> bool:
        """The adaptive time step about to be taken is below ``min_dt_ratio`` x numerics.dt:
        the Courant number stays in bounds while the velocities run away, so the flow has
        blown up (a stop)."""
        return self.adaptive and dt < self.cfg.min_dt_ratio * self.dt0

    def collapse_reason(self, dt: float, vmax: float, step: int, time: float) -> str:
        return (f"the adaptive time step collapsed to {dt:.3g} s (below {self.cfg.min_dt_ratio:g} x "
                f"numerics.dt) with velocities up to {vmax:.3g} m/s at step {step} (t = {time:.6g} s): "
                f"the flow has blown up; likely fix: reduce numerics.dt or numerics.courant")

    def judge(self, info, health: HealthReport, removed_total: int, dt: float) -> Verdict:
        c = self.cfg
        warnings = []

        def trouble(policy, reason, shrink=False, undo=True, key=None):
            if shrink and self.adaptive and self.retries < c.retries:
                self.retries += 1
                return Verdict("retry", reason, dt=dt * 0.5)
            if policy == "stop":
                return Verdict("stop", reason, undo=undo)
            # one warning per kind of trouble, not per step
            key = key or " ".join(reason.split(" ")[0:2])
            if key not in self.warned:
                self.warned.add(key)
                warnings.append(reason)
            return None

        if health.nonfinite:
            v = trouble(c.nonfinite, f"non-finite values: {health.nonfinite} particles have a NaN or Inf "
                                     f"position, velocity or pressure (first: particle {health.first_bad})",
                        shrink=True)
            if v:
                return v
        if health.courant > c.courant_limit:
            v = trouble(c.courant, f"Courant number {health.courant:.3g} above the limit {c.courant_limit:g} "
                                   f"(dt = {dt:.3g} s)", shrink=True)
            if v:
                return v
        if health.max_move > c.max_move:
            v = trouble(c.move, f"particle {health.fastest} moved {health.max_move:.3g} l0 in one step "
                                f"(limit {c.max_move:g} l0)", shrink=True)
            if v:
                return v
        self.cg_streak = 0 if info.solve.converged else self.cg_streak + 1
        if not math.isfinite(info.solve.residual):
            # not a solve that needs more iterations: its arithmetic left the number range
            v = trouble(c.nonfinite, f"the pressure solve overflowed (relative residual {info.solve.residual} "
                                     f"after {info.solve.iterations} iterations)", shrink=True)
            if v:
                return v
        if self.cg_streak >= c.cg_failures:
            v = trouble(c.cg, f"the pressure solve did not converge in {self.cg_streak} consecutive steps "
                              f"(last: {info.solve.iterations} iterations, relative residual "
                              f"{info.solve.residual:.3g})")
            if v:
                return v
        if self.speed_scale == self.speed_scale and health.vmax > c.speed_limit * self.speed_scale:
            v = trouble(c.speed, f"speed {health.vmax:.3g} m/s = {health.vmax / self.speed_scale:.3g} sqrt(2 g H), "
                                 f"above the limit {c.speed_limit:g}", undo=False, key="speed")
            if v:
                return v
        if removed_total > c.lost_fraction * self.n_fluid0:
            v = trouble(c.lost, f"{removed_total} particles lost (left the domain or crossed a wall), more than "
                                f"{100 * c.lost_fraction:g}% of the {self.n_fluid0} fluid particles",
                        undo=False)  # a sound state: the particles really left
            if v:
                return v
        v = self.judge_energy(health.energy_change, info.time)
        if v.action == "stop":
            return v
        self.retries = 0
        return Verdict("ok", warnings=tuple(warnings) + v.warnings)


FIXES = {
    "the pressure solve overflowed": "check the scene's magnitudes (physics.rho, physics.gravity, particles.l0, numerics.dt): "
                  "the pressure's arithmetic left the floating-point range",
    "non-finite": "reduce dt (or numerics.courant), check the scene for overlapping particles",
    "Courant": "reduce numerics.courant (the adaptive step: 0.2 by default), or dt where courant = 0",
    "particle": "reduce dt or numerics.courant; a particle squeezed between walls also does this",
    "the pressure solve": "raise numerics.cg_max_iter or numerics.cg_tol, or reduce dt",
    "lost": "enlarge [domain], close the tank, or raise health.lost_fraction if the splash is expected",
    "energy": "reduce dt or numerics.courant; the method creates energy in this flow (README: Validation)",
    "speed": "reduce dt or numerics.courant; isolated particles are being accelerated",
}


def likely_fix(reason: str) -> str:
    for key, fix in FIXES.items():
        if reason.startswith(key) or key in reason.split(" ")[0:3]:
            return fix
    return "reduce dt"
