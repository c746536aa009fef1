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
from .linalg import PCG, SolveInfo
from .params import SolverParams
from .pressure import PressureSystem
from .state import ParticleState
from .step import StepKernels


@dataclass
class StepInfo:
    """What one step did: its dt, the pressure solve, particles removed, rows pinned."""

    step: int
    time: float
    dt: float
    solve: SolveInfo
    removed: int
    pinned: int


class Simulation:
    """An MPS simulation of the particles ``x`` (N, dim) of kinds ``kind`` in a domain box.

    Particles leaving ``[domain_lo, domain_hi)`` are removed and counted.
    """

    def __init__(self, x, kind, params: SolverParams, domain_lo, domain_hi, v=None, capacity=None):
        backend.current()  # init() must have run
        x = np.asarray(x, np.float64)
        if x.ndim != 2 or x.shape[1] != params.dim:
            raise ValueError(f"x must have shape (N, {params.dim})")
        self.params = params
        self.dim = params.dim
        self.precision = backend.current()["precision"]
        self.tol = params.tolerance(self.precision)
        self.state = ParticleState(capacity or len(x), self.dim)
        self.state.load(x, kind, v=v)
        self.grid = NeighbourGrid(self.state, domain_lo, domain_hi, params.re_max)
        self.ppe = PressureSystem(self.state, self.grid, params)
        self.kernels = StepKernels(self.state, self.grid, params)
        self.pcg = PCG(self.state.capacity)
        self.time = 0.0
        self.steps = 0
        self.removed = 0
        self.last: Optional[StepInfo] = None
        self.cg_iterations_total = 0
        self.unconverged = 0
        # Particles outside the domain at start are removed now, not in the middle of a step.
        self.removed += self.grid.build()

    # ---- time step -----------------------------------------------------------------------
    def choose_dt(self) -> float:
        """Fixed dt, or with courant > 0: min(dt, C l0/max|u|, viscous bound)."""
        p = self.params
        dt = p.dt
        if p.courant > 0:
            vmax = self.kernels.max_speed()
            if vmax > 0:
                dt = min(dt, p.courant * p.l0 / vmax)
            if p.nu > 0:
                dt = min(dt, p.viscous_number * p.l0 ** 2 / p.nu)
        return dt

    def step(self, dt: Optional[float] = None) -> StepInfo:
        """Advance one semi-implicit step (see :mod:`step` for the sequence)."""
        p = self.params
        dt = self.choose_dt() if dt is None else float(dt)
        k = self.kernels
        removed = self.grid.build()
        k.explicit(dt)
        if p.collision:
            k.collision(dt)
        # r* differs from r by up to C*l0: rebuild so every radius is searched exactly
        removed += self.grid.build()
        k.number_density()
        self.ppe.mark_rows(dt)
        pinned = self.ppe.anchor()
        self.ppe.source(dt, p.source, p.source_gradient == "corrected", p.gamma)
        info = self.pcg.solve(self.ppe, self.state.p, self.ppe.rhs, self.tol, p.cg_max_iter)
        if p.clamp_negative:
            k.clamp_negative()
        k.correct(dt)
        self.time += dt
        self.steps += 1
        self.removed += removed
        self.cg_iterations_total += info.iterations
        self.unconverged += 0 if info.converged else 1
        self.last = StepInfo(self.steps, self.time, dt, info, removed, pinned)
        return self.last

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
        for obj in (self.pcg, self.kernels, self.ppe, self.grid, self.state):
            obj.release()
