"""Simulation: owns the state, the neighbour structures, the PPE and the solver, and runs
the step.

It orchestrates and does not compute: every number comes from a kernel in :mod:`.step`,
:mod:`.pressure`, :mod:`~taichi_mps.linalg` or :mod:`~taichi_mps.search`.  Nothing in
:meth:`Simulation.step` allocates fields or copies whole arrays to the host.

The neighbour list and what reads it (the PPE, the step kernels) form one
:class:`Workers` bundle: when a crowd outgrows the list the bundle is rebuilt whole, and
the step asks for the current bundle after each refresh instead of holding on to parts of
an old one.  :meth:`Simulation.state_dict` / :meth:`Simulation.load_state_dict` own what a
checkpoint holds; the undo buffer (:mod:`.undo`) holds the state at the start of a step.
"""
import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .. import backend
from ..linalg.jacobi import Jacobi
from ..linalg.pcg import PCG, SolveInfo
from ..linalg.ssor import SSOR
from ..linalg.twolevel import CoarseStorageShort, TwoLevel
from ..search.grid import NeighbourGrid
from ..search.nlist import NeighbourList
from ..state import FLUID, WALL, ParticleState
from . import memory
from .collision import DynamicCollision
from .reaction import Reaction
from .frame import FrameForce
from .health import HealthCheck, HealthReport
from .moving import MovingSolids
from .params import SolverParams
from .pressure import PressureSystem
from .shifting import Shifting
from .sponge import Sponge
from .step import StepKernels
from .stepping import TimeStepper
from .undo import StateBuffer

# the keys of state_dict() besides the particle arrays x, v, p, kind
COUNTERS = ("time", "steps", "removed", "cg_total", "unconverged", "list_builds")


@dataclass
class StepInfo:
    """What one step did: its dt, the pressure solve, particles removed, rows pinned."""

    step: int
    time: float
    dt: float
    solve: SolveInfo
    removed: int
    pinned: int
    health: Optional[HealthReport] = None


# the phases of a step, in order, at whose ends a timer and the observers are called; "step"
# is the end of the whole step (time and counters advanced, StepInfo in ``sim.last``)
PHASES = ("grid", "explicit", "density_surface", "ppe_source", "cg", "pressure_gradient", "step")
# the terms that move the fluid, each after the kernel that applies it: observers only (an
# energy budget per term, :mod:`.energy_terms`); "explicit" ends after the first two,
# "pressure_gradient" after the last three (those that run)
TERMS = ("gravity_viscosity", "collision", "pressure", "fluid_collision", "sponge", "shifting")


def _no_mark(phase):
    pass


@dataclass
class Workers:
    """The neighbour list and the objects that read it, built and replaced together."""

    nlist: NeighbourList
    ppe: PressureSystem
    kernels: StepKernels
    shifting: Optional[Shifting] = None
    collision: Optional[DynamicCollision] = None

    def release(self):
        for obj in (self.collision, self.shifting, self.kernels, self.ppe, self.nlist):
            if obj is not None:
                obj.release()


class Simulation:
    """An MPS simulation of the particles ``x`` (N, dim) of kinds ``kind`` in a domain box.

    Particles leaving ``[domain_lo, domain_hi)`` are removed and counted, at the next
    rebuild of the neighbour list (within half a skin of motion).
    """

    def __init__(self, x, kind, params: SolverParams, domain_lo, domain_hi, v=None, capacity=None,
                 solids=(), loads=False, moving=(), sponges=(), frame_motion=None):
        """``solids``: wall regions (outer_lo, outer_hi, hollow_lo, hollow_hi[, moving solid])
        inside which a fluid particle has leaked through a wall; it is then removed and counted
        (a region of a moving solid, by its index in ``moving``, is tested in the solid's frame).
        ``loads``: book what the fluid exchanges with every wall and dummy particle
        (:meth:`take_impulse`).  ``moving``: (particle ids, :class:`~.motion.Motion`) of each
        solid in prescribed motion (:mod:`.moving`; needs ``loads``).  ``sponges``: wave-absorbing
        zones (:class:`~.sponge.Sponge`'s).  ``frame_motion``: a :class:`~.motion.Motion` whose
        frame the run is in, its inertial forces on the fluid (:mod:`.frame`; the walls stay)."""
        backend.current()  # init() must have run
        x = np.asarray(x, np.float64)
        if x.ndim != 2 or x.shape[1] != params.dim:
            raise ValueError(f"x must have shape (N, {params.dim})")
        self.params = params
        self.dim = params.dim
        self.precision = backend.current()["precision"]
        self.tol = params.tolerance(self.precision)
        self.state = ParticleState(capacity or len(x), self.dim)
        kinds = np.asarray(kind)
        self._unknowns = int(((kinds == FLUID) | (kinds == WALL)).sum())
        self.state.load(x, kind, v=v)
        self.skin = params.skin
        self.radius = params.re_max + self.skin
        # the list's inner section serves the operators of the smaller radii (number density,
        # gradient: 2.1 l0 against the Laplacian's 3.1 by default); none where they are equal
        self.inner_radius = params.re_inner
        self.list_builds = 0
        self._list_valid = False
        self.grid = NeighbourGrid(self.state, domain_lo, domain_hi, self.radius)
        self.reaction = Reaction(self.state, params) if loads else None
        self.frame = (FrameForce(self.state, frame_motion, params.gravity, params.rho * params.l0 ** self.dim)
                      if frame_motion is not None else None)
        self.impulse_since = 0.0  # the time the reaction's interval began
        self.impulse_total = np.zeros(self.dim)  # what all solids received, over the intervals taken
        # Room for every neighbour within the list radius at 1.5x the ideal lattice's count
        # (2x in 2D, where it is cheap); a denser crowd grows the list (see _build_list).
        self.workers = None
        self.pcg = None
        self.coarse = None
        self._make_workers(memory.list_entries(self.state.capacity, self.dim, params.l0, self.radius),
                           memory.list_entries(self.state.capacity, self.dim, params.l0,
                                               self.inner_radius + self.skin) if self.inner_radius else 0)
        self.time = 0.0
        self.steps = 0
        self.removed = 0
        self.last: Optional[StepInfo] = None
        self.cg_iterations_total = 0
        self.unconverged = 0
        self.undo_buffer = StateBuffer(self.state)
        self.moving = None
        if moving:
            if self.reaction is None:
                raise ValueError("moving solids need loads=True (their work is booked from the reaction)")
            self.moving = MovingSolids(self.state, moving, self.undo_buffer, self.reaction)
            self.moving.place(0.0)
        self.health = HealthCheck(self.state, self.undo_buffer, params.l0, solids, frames=self.moving,
                                  work=[w for w in (self.moving, self.frame) if w is not None])
        self.sponge = Sponge(self.state, sponges) if sponges else None
        m = params.rho * params.l0 ** self.dim
        fluid = kinds == FLUID
        v0 = np.zeros_like(x) if v is None else np.asarray(v, np.float64)
        self.health.track_energy(m, params.gravity, x, 0.5 * m * float((v0[fluid] ** 2).sum()))
        self._saved = None
        self._observers = []
        # Particles outside the domain at start are removed now, not in the middle of a step.
        self.removed += self.rebuild_neighbours()

    def _make_workers(self, entries: int, inner_entries: int = 0, pairs: int = 0):
        """The neighbour list (``entries``, and ``inner_entries`` in its inner section) and
        everything that reads it, the PPE's pair store with room for ``pairs`` (0: as many
        as before, or the first guess) (rebuilt whole when the list or the store grows)."""
        p = self.params
        if self.workers is not None:
            pairs = max(pairs, self.workers.ppe.max_pairs)
            self.workers.release()
        pairs = pairs or memory.pair_entries(self._unknowns, self.dim, p.l0, p.re_lap)
        nlist = NeighbourList(self.state, self.grid, self.radius, entries, self.inner_radius,
                              self.inner_radius + self.skin, inner_entries)
        ppe = PressureSystem(self.state, self.grid, nlist, p, store_weights=p.pair_weights, max_pairs=pairs)
        self.workers = Workers(nlist=nlist, ppe=ppe, kernels=StepKernels(self.state, nlist, p, self.reaction,
                                                                                 frame=self.frame),
                               shifting=Shifting(self.state, nlist, ppe.surface, p) if p.shifting else None,
                               collision=(DynamicCollision(self.state, nlist, p)
                                          if p.collision and p.collision_model == "dynamic" else None))
        self._make_solver(self.coarse.band_entries if self.coarse is not None else None)

    # the current workers, for accessors, benchmarks and tests (the step reads self.workers)
    @property
    def nlist(self):
        return self.workers.nlist

    @property
    def ppe(self):
        return self.workers.ppe

    @property
    def kernels(self):
        return self.workers.kernels

    def _make_solver(self, band_entries=None):
        """The PCG and its preconditioner; the two-level one with room for ``band_entries``
        (default: a guess from the particle count; grown on demand)."""
        p = self.params
        for old in (self.pcg, self.coarse):
            if old is not None:
                old.release()
        kind = p.resolved_preconditioner(backend.current()["device_arch"], self._unknowns)
        self.coarse = None
        if kind == "twolevel":
            # ~ n_coarse * bandwidth: aggregates of a few l0 across, a band of one row
            # (2D) or one plane (3D) of cells
            band_entries = band_entries or memory.initial_band(self.state.capacity)
            self.coarse = pre = TwoLevel(self.grid, self.state.capacity, band_entries)
        elif kind == "ssor":
            pre = SSOR(self.state.capacity, p.ssor_omega)
        else:
            pre = Jacobi()
        # Where the PCG unrolls its batch (not on the CPU, which solves in one launch), two
        # iterations a launch, not eight: each unrolled copy of the coarse solve costs ~2 s of
        # JIT (batch 8: ~17 s to compile, batch 2: ~5 s, measured).
        batch = 2 if kind == "twolevel" else 8
        self.pcg = PCG(self.state.capacity, preconditioner=pre, batch=batch)

    def _solve(self):
        p = self.params
        try:
            return self.pcg.solve(self.ppe, self.state.p, self.ppe.rhs, self.tol, p.cg_max_iter)
        except CoarseStorageShort as short:
            # kernels of the new PCG compile once; the band then keeps its size
            grow = int(short.need * 1.5) + 64
            memory.check_growth("two-level preconditioner's band",
                                (grow - self.coarse.band_entries) * memory.real_bytes(self.precision))
            self._make_solver(grow)
            return self.pcg.solve(self.ppe, self.state.p, self.ppe.rhs, self.tol, p.cg_max_iter)

    def rebuild_neighbours(self) -> int:
        """Grid and neighbour list at the current positions; returns particles removed
        (the workers are replaced if the list had to grow)."""
        removed = self.grid.build()
        self._build_list()
        self._list_valid = True
        self.list_builds += 1
        return removed

    def refresh_neighbours(self) -> int:
        """Rebuild the list if a particle has moved half the skin since it was built (or
        always, with no skin); returns particles removed.  Between rebuilds every pair
        within re_max is still in the list, so the operators see exactly the pairs a fresh
        search would find."""
        if self.skin > 0.0 and self._list_valid and 2.0 * self.nlist.max_move() < self.skin:
            return 0
        return self.rebuild_neighbours()

    def invalidate_neighbours(self):
        """Make the next step rebuild the list (after undo, or at a checkpoint so that a
        resumed run and the uninterrupted one build it at the same step)."""
        self._list_valid = False

    def _build_list(self):
        nl = self.nlist
        need = nl.build()
        inner = nl.inner_needed
        if need > nl.max_entries or inner > nl.max_inner:
            import warnings

            grow = max(nl.max_entries, int(need * 1.25) + 64)
            grow_inner = max(nl.max_inner, int(inner * 1.25) + 64) if nl.max_inner else 0
            memory.check_growth("neighbour list", memory.list_bytes(grow - nl.max_entries)
                                + 4 * (grow_inner - nl.max_inner))
            warnings.warn(f"neighbour list grown from {nl.max_entries} + {nl.max_inner} to {grow} + "
                          f"{grow_inner} entries (particles crowded beyond the reserve); kernels recompile once")
            self._make_workers(grow, grow_inner)
            self.nlist.build()

    def _grow_pairs(self, need: int, dt: float):
        """A PPE pair store for ``need`` entries and more (a crowd denser than the reserve):
        new workers over the same list, the rows marked again; returns the new workers."""
        import warnings

        old = self.ppe.max_pairs
        grow = int(need * 1.25) + 64
        memory.check_growth("PPE pair store", memory.pair_bytes(grow - old, self.precision))
        warnings.warn(f"PPE pair store grown from {old} to {grow} entries (particles crowded beyond "
                      f"the reserve); kernels recompile once")
        nl = self.nlist
        self._make_workers(nl.max_entries, nl.max_inner, grow)
        self.nlist.build()
        self.ppe.mark_rows(dt)
        return self.workers

    # ---- time step -----------------------------------------------------------------------
    def choose_dt(self) -> float:
        """Fixed dt, or with courant > 0: min(dt, C l0/max|u|, C sqrt(l0/|g|), viscous bound).

        The gravity term is the usual force criterion: it bounds the first steps from rest,
        where max|u| = 0 says nothing.  max|u| includes the moving solids' particles (their
        motion's speed at the step's start: a wall started impulsively moves the fluid only
        after the step)."""
        p = self.params
        dt = p.dt
        if p.courant > 0:
            vmax = self.kernels.max_speed()
            if self.moving is not None:
                vmax = max(vmax, self.moving.max_speed(self.time))
            if vmax > 0:
                dt = min(dt, p.courant * p.l0 / vmax)
            g = math.sqrt(sum(c * c for c in p.gravity))
            if g > 0:
                dt = min(dt, p.courant * math.sqrt(p.l0 / g))
            if p.nu > 0:
                dt = min(dt, p.viscous_number * p.l0 ** 2 / p.nu)
        return dt

    def max_speed(self) -> float:
        """max |u| over the fluid (one device reduction)."""
        return self.workers.kernels.max_speed()

    def add_observer(self, observer: Callable[["Simulation", str], None]):
        """Call ``observer(sim, phase)`` at the end of every phase of every step (:data:`PHASES`:
        "cg" is after the solve and before negative pressures are clamped, "step" after the
        counters advanced) and after each term that moves the fluid (:data:`TERMS`).  An observer reads the state (``to_numpy``, the PPE's fields) and
        must not change it; it is how a trace follows a run without patching the step."""
        self._observers.append(observer)

    def remove_observer(self, observer):
        self._observers.remove(observer)

    def _marker(self, timer):
        if not self._observers:
            return timer
        observers = tuple(self._observers)

        def mark(phase):
            if timer is not None:
                timer(phase)
            for ob in observers:
                ob(self, phase)
        return mark

    def step(self, dt: Optional[float] = None, timer=None) -> StepInfo:
        """Advance one semi-implicit step (see :mod:`.step` for the sequence).

        ``timer``, if given, is called as ``timer(phase)`` after each phase but the last (the
        benchmark synchronises the device there); ``None`` in normal runs.  Observers
        (:meth:`add_observer`) are called after every phase.
        """
        p = self.params
        dt = self.choose_dt() if dt is None else float(dt)
        mark = self._marker(timer) or _no_mark
        term = self._marker(None) or _no_mark   # the terms: observers only, no timer
        if self.frame is not None:
            self.frame.set(self.time + 0.5 * dt)
        self.undo_buffer.save()
        if self.reaction is not None:
            self.reaction.commit()  # the previous step was accepted
        self._saved = (self.time, self.steps, self.removed, self.cg_iterations_total, self.unconverged, self.last)
        removed = self.refresh_neighbours()
        mark("grid")
        self.workers.kernels.explicit(dt)
        if self.moving is not None:
            self.moving.place(self.time + dt)   # the walls where the step ends (motion.py)
        term("gravity_viscosity")
        if p.collision:
            self.workers.kernels.collision(dt)
            term("collision")
        mark("explicit")
        # the explicit move took every particle to r*: check the skin again (the workers
        # are replaced if the list grows, so each phase below reads the current bundle)
        removed += self.refresh_neighbours()
        w = self.workers
        mark("grid")
        w.kernels.number_density()
        need = w.ppe.mark_rows(dt)
        if need > w.ppe.max_pairs:
            w = self._grow_pairs(need, dt)
        pinned = w.ppe.anchor()
        mark("density_surface")
        w.ppe.source(dt, p.source, p.source_gradient == "corrected", p.gamma)
        mark("ppe_source")
        info = self._solve()
        if p.surface_pressure != "zero":
            w.ppe.set_dirichlet(self.state.p)
        mark("cg")
        w.kernels.correct(dt)   # p = max(p, 0) first with clamp_negative
        term("pressure")
        if w.collision is not None:
            w.collision.collide(dt)
            term("fluid_collision")
        if self.sponge is not None:
            self.sponge.damp(dt)
            term("sponge")
        if w.shifting is not None:
            w.shifting.shift(dt)
            term("shifting")
        if self.moving is not None:
            self.moving.book_work(dt)
        if self.frame is not None:
            self.frame.book_work(dt)
        mark("pressure_gradient")
        health = self.health.check(dt)
        removed += health.leaked
        self.time += dt
        self.steps += 1
        self.removed += removed
        self.cg_iterations_total += info.iterations
        self.unconverged += 0 if info.converged else 1
        self.last = StepInfo(self.steps, self.time, dt, info, removed, pinned, health)
        if self._observers:
            for ob in tuple(self._observers):
                ob(self, "step")
        return self.last

    def undo(self):
        """Return to the state at the start of the last step (the last good state)."""
        if self._saved is None:
            raise RuntimeError("no step to undo")
        self.undo_buffer.restore()
        if self.reaction is not None:
            self.reaction.discard()
        for w in (self.moving, self.frame):
            if w is not None:
                w.undo_work()
        self.invalidate_neighbours()
        (self.time, self.steps, self.removed, self.cg_iterations_total, self.unconverged,
         self.last) = self._saved
        self._saved = None

    def run(self, until: float, callback: Optional[Callable[["Simulation", StepInfo], None]] = None,
            policy=None):
        """Step until ``time >= until`` (the last step is shortened to land on it), by the
        same :class:`~.stepping.TimeStepper` as a scene run.  With a ``policy``
        (:class:`~.health.HealthPolicy`) bad steps are retried or stop the loop; returns
        the last :class:`StepInfo`."""
        eps = 1e-9 * max(1.0, abs(until))
        stepper = TimeStepper(self, policy)
        while self.time < until - eps:
            adv = stepper.advance(until)
            if adv.info is not None and callback is not None:
                callback(self, adv.info)
            if adv.stopped:
                break
        return self.last

    # ---- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything that defines the trajectory from here: the particle arrays (numpy)
        and the clock and counters (``COUNTERS``)."""
        snap = self.state.to_numpy()
        out = {k: snap[k] for k in ("x", "v", "p", "kind")}
        out.update(time=self.time, steps=self.steps, removed=self.removed,
                   cg_total=self.cg_iterations_total, unconverged=self.unconverged, list_builds=self.list_builds)
        if self.reaction is not None:
            self.reaction.commit()
            out.update(impulse=self.reaction.impulse.to_numpy(), impulse_since=self.impulse_since,
                       impulse_total=",".join(repr(float(c)) for c in self.impulse_total))
        if self.moving is not None:
            out.update(work=repr(self.moving.work_done()))
        if self.frame is not None:
            out.update(frame_work=repr(self.frame.work_done()))
        return out

    def load_state_dict(self, d: dict):
        """Continue from a :meth:`state_dict`; raises ``ValueError`` on a shape mismatch."""
        st = self.state
        x = np.asarray(d["x"])
        if x.shape != (st.capacity, st.dim):
            raise ValueError(f"the state holds {x.shape[0]} particles in {x.shape[1]}D, this "
                             f"simulation has {st.capacity} in {st.dim}D")
        real = backend.np_real()
        st.x.from_numpy(x.astype(real))
        st.v.from_numpy(np.asarray(d["v"]).astype(real))
        st.p.from_numpy(np.asarray(d["p"]).astype(real))
        st.kind.from_numpy(np.asarray(d["kind"]).astype(np.int32))
        self.time = float(d["time"])
        self.steps = int(d["steps"])
        self.removed = int(d.get("removed", 0))
        self.cg_iterations_total = int(d.get("cg_total", 0))
        self.unconverged = int(d.get("unconverged", 0))
        # cumulative like the steps (a checkpoint of an older version has none: from here on)
        self.list_builds = int(d.get("list_builds", self.list_builds))
        if self.reaction is not None:
            # a checkpoint of a run without loads (or an older one): the interval starts here
            imp = d.get("impulse")
            self.reaction.load(np.zeros((st.capacity, st.dim)) if imp is None else np.asarray(imp))
            self.impulse_since = float(d.get("impulse_since", self.time)) if imp is not None else self.time
            total = str(d.get("impulse_total", "") or "")
            self.impulse_total = (np.array([float(c) for c in total.split(",")]) if total and imp is not None
                                  else np.zeros(self.dim))
        if self.moving is not None:
            self.moving.set_work(float(d.get("work", 0.0)))
        if self.frame is not None:
            self.frame.set_work(float(d.get("frame_work", 0.0)))
        self.last = None
        self._saved = None
        self.invalidate_neighbours()

    # ---- accessors for probes, I/O and tests -----------------------------------------------
    def to_numpy(self) -> dict:
        return self.state.to_numpy()

    def take_impulse(self):
        """(impulse, interval): what every wall and dummy particle received from the fluid
        since the last call (or the start), (capacity, dim) numpy in N s, and that interval's
        length in s (:mod:`.reaction`).  Needs ``loads=True``."""
        self._need_reaction()
        out = self.reaction.take(), self.time - self.impulse_since
        self.impulse_since = self.time
        self.impulse_total = self.impulse_total + out[0].astype(np.float64).sum(axis=0)
        return out

    def wall_forces(self):
        """The pressure force the fluid exerts on every wall particle now, as the next step's
        correction would book it (:mod:`.reaction`), (capacity, dim) numpy, zero rows for other
        particles; no step is taken.  The list is refreshed first exactly as the next step would
        refresh it, so asking does not change the run.  Needs ``loads=True``."""
        self._need_reaction()
        self.removed += self.refresh_neighbours()
        self.reaction.commit()
        self.workers.kernels.pressure_reaction_now()
        out = self.reaction.step.to_numpy()
        self.reaction.discard()
        return out

    def work_done(self) -> float:
        """W: the work the moving solids, or the moving frame's inertial forces, have done on the
        fluid since the start (0: none moves)."""
        return sum(w.work_done() for w in (self.moving, self.frame) if w is not None)

    def _need_reaction(self):
        if self.reaction is None:
            raise RuntimeError("this simulation books no loads (made without loads=True)")

    def release(self):
        """Free every field now (also done when the object is garbage-collected)."""
        for obj in (self.pcg, self.coarse, self.workers, self.health, self.moving, self.frame, self.undo_buffer,
                    self.reaction, self.grid, self.state):
            if obj is not None:
                obj.release()
