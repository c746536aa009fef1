"""Verlet neighbour list (CSR): the neighbours of every particle within one radius.

Built from the grid with radius ``re_max + skin`` and reused, step after step, by every
operator (viscosity, collision, number density, free surface, PPE source, the PCG matvec,
pressure gradient) through the same ``for_each_neighbour`` interface as the grid, so the
operators do not know which one they get.  Each visit tests the exact radius at the current
positions, so the result is the same as a fresh search as long as no pair has closed in by
more than the skin: the owner rebuilds once some particle has moved ``skin/2`` since the
last build (:meth:`NeighbourList.max_move`; Verlet 1967, Phys. Rev. 159; Allen &
Tildesley, Computer Simulation of Liquids, §5.3).  It saves scanning the 3^d cell block
(in 2D about three candidates per real neighbour) in every operator and in every one of
the CG iterations, and the rebuild itself on most steps.

Entries are stored in the grid's visiting order (cells in a fixed order, ids sorted within
each cell); the PPE then moves each row's matvec entries to its front by deterministic
swaps, so sums over the list are reproducible run after run.  The capacity is fixed; ``build``
returns the number of entries needed and the owner grows the list when it overflows.
"""
import taichi as ti

from .. import backend
from .scan import BLOCK, exclusive_scan
from ..state import M_ALL, M_DUMMY, M_SOLVE, REMOVED


@ti.data_oriented
class NeighbourList(backend.FieldOwner):
    def __init__(self, state, grid, radius: float, max_entries: int):
        self.state = state
        self.grid = grid
        self.dim = state.dim
        self.capacity = state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.radius = float(radius)
        self.max_entries = int(max_entries)
        fb = self._open_fields()
        self.count = ti.field(ti.i32)
        self.n_solve = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.count, self.n_solve)
        self.start = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity + 1).place(self.start)
        self.block_sum = ti.field(ti.i32)
        fb.dense(ti.i, (self.capacity + BLOCK) // BLOCK + 1).place(self.block_sum)
        self.nbr = ti.field(ti.i32)
        fb.dense(ti.i, self.max_entries).place(self.nbr)
        self.x_ref = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.x_ref)
        self.moved = ti.field(float)
        fb.place(self.moved)
        self._close_fields()

    def _count_body(self):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            acc.n += 1
        return body

    def _fill_body(self):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if acc.k < self.max_entries:
                self.nbr[acc.k] = j
            acc.k += 1
        return body

    @ti.kernel
    def _build(self) -> ti.i32:
        # count, scan, fill in one launch; the fill is skipped when the list is too short
        # (the owner grows it and builds again)
        for i in range(self.capacity):
            n = 0
            if self.state.kind[i] != REMOVED:
                acc = ti.Struct(n=0)
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_ALL,
                                             ti.static(self._count_body()), acc)
                n = acc.n
            self.count[i] = n
        exclusive_scan(self.count, self.start, self.block_sum, self.capacity)
        # fluid and wall neighbours first, then dummies: the PPE reads only the first part
        for i in range(self.capacity):
            self.x_ref[i] = self.state.x[i]
            if self.state.kind[i] != REMOVED and self.start[self.capacity] <= self.max_entries:
                acc = ti.Struct(k=self.start[i])
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_SOLVE,
                                             ti.static(self._fill_body()), acc)
                self.n_solve[i] = acc.k - self.start[i]
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_DUMMY,
                                             ti.static(self._fill_body()), acc)
        return self.start[self.capacity]

    def build(self) -> int:
        """Rebuild from the grid; returns the entries needed (> max_entries: not filled)."""
        return int(self._build())

    @ti.kernel
    def max_move(self) -> float:
        """Largest distance a particle has moved since the last build (inf for a
        non-finite position)."""
        self.moved[None] = 0.0
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] != REMOVED:
                d = self.state.x[i] - self.x_ref[i]
                d2 = d.dot(d)
                if not d2 <= 1e30:  # NaN compares false: rebuild, and the grid removes it
                    d2 = 1e30
                ti.atomic_max(self.moved[None], d2)
        return ti.sqrt(self.moved[None])

    @ti.func
    def for_each_neighbour(self, i, xi, re, mask: ti.template(), body: ti.template(), acc: ti.template()):
        """Same contract as :meth:`NeighbourGrid.for_each_neighbour`; ``re <= radius``."""
        for k in range(self.start[i], self.start[i + 1]):
            j = self.nbr[k]
            if (mask >> self.state.kind[j]) & 1:
                rij = self.state.x[j] - xi
                r2 = rij.dot(rij)
                if r2 < re * re and r2 > 0.0:
                    body(i, j, rij, ti.sqrt(r2), acc)

    @ti.func
    def entries(self, i):
        """(first, end) of particle i's entries, for loops that keep per-entry data."""
        return self.start[i], self.start[i + 1]

    @ti.func
    def solve_entries(self, i):
        """(first, end) of the fluid and wall entries of particle i (they come first)."""
        return self.start[i], self.start[i] + self.n_solve[i]
