"""Simulation: owns the state, the grid, the PPE and the solver, and runs the step.

It orchestrates and does not compute: every number comes from a kernel in :mod:`step`,
:mod:`pressure` or :mod:`linalg`.  Nothing in :meth:`Simulation.step` allocates fields or
copies whole arrays to the host.
"""
import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from . import backend
from .grid import NeighbourGrid
from .health import HealthCheck, HealthReport
from .coarse import CoarseCorrection
from .linalg import PCG, CoarseStorageShort, SolveInfo
from .nlist import NeighbourList
from .params import SolverParams
from .pressure import PressureSystem
from .state import FLUID, WALL, ParticleState
from .step import StepKernels
from .weights import lattice_constants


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


def _no_timer(phase):
    pass


class Simulation:
    """An MPS simulation of the particles ``x`` (N, dim) of kinds ``kind`` in a domain box.

    Particles leaving ``[domain_lo, domain_hi)`` are removed and counted, at the next
    rebuild of the neighbour list (within half a skin of motion).
    """

    def __init__(self, x, kind, params: SolverParams, domain_lo, domain_hi, v=None, capacity=None,
                 solids=()):
        """``solids``: wall regions (outer_lo, outer_hi, hollow_lo, hollow_hi) inside which a
        fluid particle has leaked through a wall; it is then removed and counted."""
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
        self.list_builds = 0
        self._list_valid = False
        self.grid = NeighbourGrid(self.state, domain_lo, domain_hi, self.radius)
        # Room for every neighbour within the list radius at 1.5x the ideal lattice's count
        # (2x in 2D, where it is cheap); a denser crowd grows the list (see _build_list).
        ideal = lattice_constants(self.dim, params.l0, self.radius).count
        self._make_workers(int(self.state.capacity * ideal * (2.0 if self.dim == 2 else 1.5)) + 64)
        self.time = 0.0
        self.steps = 0
        self.removed = 0
        self.last: Optional[StepInfo] = None
        self.cg_iterations_total = 0
        self.unconverged = 0
        self.health = HealthCheck(self.state, params.l0, solids)
        self._saved = None
        # Particles outside the domain at start are removed now, not in the middle of a step.
        self.removed += self.rebuild_neighbours()

    def _make_workers(self, entries: int):
        """The neighbour list and everything that reads it (rebuilt when the list grows)."""
        p = self.params
        for old in ("kernels", "ppe", "nlist"):
            if hasattr(self, old):
                getattr(self, old).release()
        self.nlist = NeighbourList(self.state, self.grid, self.radius, entries)
        self.ppe = PressureSystem(self.state, self.grid, self.nlist, p, store_weights=p.pair_weights)
        self.kernels = StepKernels(self.state, self.nlist, p)
        self._make_solver(getattr(self, "coarse", None) and self.coarse.band_entries)

    def _make_solver(self, band_entries=None):
        """The PCG, and for the two-level preconditioner its coarse correction with room
        for ``band_entries`` (default: a guess from the particle count; grown on demand)."""
        p = self.params
        for old in ("pcg", "coarse"):
            if getattr(self, old, None) is not None:
                getattr(self, old).release()
        kind = p.resolved_preconditioner(backend.current()["device_arch"], self._unknowns)
        self.coarse = None
        if kind == "twolevel":
            # ~ n_coarse * bandwidth: aggregates of a few l0 across, a band of one row
            # (2D) or one plane (3D) of cells
            band_entries = band_entries or max(4096, 16 * self.state.capacity)
            self.coarse = CoarseCorrection(self.grid, self.state.capacity, band_entries)
        # Two iterations a launch, not eight: each unrolled copy of the coarse solve costs
        # ~2 s of JIT (batch 8: ~17 s to compile, batch 2: ~5 s, measured), and the extra
        # launches cost ~0.1 ms each against a ~0.7 ms iteration.
        batch = 2 if kind == "twolevel" else 8
        self.pcg = PCG(self.state.capacity, preconditioner=kind, omega=p.ssor_omega, coarse=self.coarse, batch=batch)

    def _solve(self):
        p = self.params
        try:
            return self.pcg.solve(self.ppe, self.state.p, self.ppe.rhs, self.tol, p.cg_max_iter)
        except CoarseStorageShort as short:
            # kernels of the new PCG compile once; the band then keeps its size
            self._make_solver(int(short.need * 1.5) + 64)
            return self.pcg.solve(self.ppe, self.state.p, self.ppe.rhs, self.tol, p.cg_max_iter)

    def rebuild_neighbours(self) -> int:
        """Grid and neighbour list at the current positions; returns particles removed."""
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
        need = self.nlist.build()
        if need > self.nlist.max_entries:
            import warnings

            warnings.warn(f"neighbour list grown from {self.nlist.max_entries} to {int(need * 1.25)} "
                          f"entries (particles crowded beyond the reserve); kernels recompile once")
            self._make_workers(int(need * 1.25) + 64)
            self.nlist.build()

    # ---- time step -----------------------------------------------------------------------
    def choose_dt(self) -> float:
        """Fixed dt, or with courant > 0: min(dt, C l0/max|u|, C sqrt(l0/|g|), viscous bound).

        The gravity term is the usual force criterion: it bounds the first steps from rest,
        where max|u| = 0 says nothing."""
        p = self.params
        dt = p.dt
        if p.courant > 0:
            vmax = self.kernels.max_speed()
            if vmax > 0:
                dt = min(dt, p.courant * p.l0 / vmax)
            g = math.sqrt(sum(c * c for c in p.gravity))
            if g > 0:
                dt = min(dt, p.courant * math.sqrt(p.l0 / g))
            if p.nu > 0:
                dt = min(dt, p.viscous_number * p.l0 ** 2 / p.nu)
        return dt

    def step(self, dt: Optional[float] = None, timer=None) -> StepInfo:
        """Advance one semi-implicit step (see :mod:`step` for the sequence).

        ``timer``, if given, is called as ``timer(phase)`` after each phase (the benchmark
        synchronises the device there); ``None`` in normal runs.
        """
        p = self.params
        dt = self.choose_dt() if dt is None else float(dt)
        k = self.kernels
        mark = timer or _no_timer
        self.health.save()
        self._saved = (self.time, self.steps, self.removed, self.cg_iterations_total, self.unconverged, self.last)
        removed = self.refresh_neighbours()
        k = self.kernels  # (rebuilt if the list grew)
        mark("grid")
        k.explicit(dt)
        if p.collision:
            k.collision(dt)
        mark("explicit")
        # the explicit move took every particle to r*: check the skin again
        removed += self.refresh_neighbours()
        k = self.kernels
        mark("grid")
        k.number_density()
        self.ppe.mark_rows(dt)
        pinned = self.ppe.anchor()
        mark("density_surface")
        self.ppe.source(dt, p.source, p.source_gradient == "corrected", p.gamma)
        mark("ppe_source")
        info = self._solve()
        mark("cg")
        if p.clamp_negative:
            k.clamp_negative()
        k.correct(dt)
        mark("pressure_gradient")
        health = self.health.check(dt)
        removed += health.leaked
        self.time += dt
        self.steps += 1
        self.removed += removed
        self.cg_iterations_total += info.iterations
        self.unconverged += 0 if info.converged else 1
        self.last = StepInfo(self.steps, self.time, dt, info, removed, pinned, health)
        return self.last

    def undo(self):
        """Return to the state at the start of the last step (the last good state)."""
        if self._saved is None:
            raise RuntimeError("no step to undo")
        self.health.restore()
        self.invalidate_neighbours()
        (self.time, self.steps, self.removed, self.cg_iterations_total, self.unconverged,
         self.last) = self._saved
        self._saved = None

    def run(self, until: float, callback: Optional[Callable[["Simulation", StepInfo], None]] = None):
        """Step until ``time >= until`` (the last step is shortened to land on it)."""
        eps = 1e-9 * max(1.0, abs(until))
        while self.time < until - eps:
            dt = min(self.choose_dt(), until - self.time)
            info = self.step(dt)
            if callback is not None:
                callback(self, info)
        return self.last

    # ---- accessors for probes, I/O and tests -----------------------------------------------
    def to_numpy(self) -> dict:
        return self.state.to_numpy()

    def release(self):
        """Free every field now (also done when the object is garbage-collected)."""
        for obj in (self.pcg, self.coarse, self.kernels, self.ppe, self.nlist, self.health, self.grid, self.state):
            if obj is not None:
                obj.release()
