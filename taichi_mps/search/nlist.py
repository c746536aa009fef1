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
each cell), so sums over the list are reproducible run after run.  The capacity is fixed; ``build``
returns the number of entries needed and the owner grows the list when it overflows.

With ``inner_radius`` the list also keeps, in a second section, the pairs within
``inner_radius + skin``: operators of radius at most ``inner_radius`` (number density,
gradient, divergence, collision, shifting at 2.1 l0) walk that one, (2.4/3.4)^d of the entries
in the default (half in 2D, a third in 3D), and the Laplacian's 3.1 l0 the whole list.
"""
import taichi as ti

from .. import backend
from .scan import BLOCK, exclusive_scan
from ..state import M_ALL, REMOVED


@ti.data_oriented
class NeighbourList(backend.FieldOwner):
    def __init__(self, state, grid, radius: float, max_entries: int, inner_radius: float = 0.0,
                 inner_reach: float = 0.0, max_inner: int = 0):
        """``radius``: the list's reach (the largest operator radius plus the skin);
        ``inner_radius`` (0: none): the largest operator radius the inner section serves,
        ``inner_reach`` its reach (``inner_radius`` plus the same skin), room for ``max_inner``
        entries."""
        self.state = state
        self.grid = grid
        self.dim = state.dim
        self.capacity = state.capacity
        self.serial_cheap = backend.serial_cheap_loops()
        self.radius = float(radius)
        self.max_entries = int(max_entries)
        self.inner_radius = float(inner_radius)
        self.inner_reach = float(inner_reach)
        self.max_inner = int(max_inner) if inner_radius > 0.0 else 0
        fb = self._open_fields()
        self.count = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.count)
        self.start = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity + 1).place(self.start)
        self.block_sum = ti.field(ti.i32)
        fb.dense(ti.i, (self.capacity + BLOCK) // BLOCK + 1).place(self.block_sum)
        # the whole list in [0, max_entries), the inner section after it
        self.nbr = ti.field(ti.i32)
        fb.dense(ti.i, self.max_entries + self.max_inner).place(self.nbr)
        if self.max_inner:
            self.icount = ti.field(ti.i32)
            fb.dense(ti.i, self.capacity).place(self.icount)
            self.istart = ti.field(ti.i32)
            fb.dense(ti.i, self.capacity + 1).place(self.istart)
            self.inner_need = ti.field(ti.i32)
            fb.place(self.inner_need)
        self.inner_needed = 0
        self.x_ref = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.x_ref)
        self.moved = ti.field(float)
        fb.place(self.moved)
        self._close_fields()

    # the count and the fill test a pair for the inner section by the same expression
    def _count_body(self):
        reach2 = self.inner_reach * self.inner_reach if self.max_inner else 0.0

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            acc.n += 1
            if rij.dot(rij) < reach2:
                acc.m += 1
        return body

    def _fill_body(self):
        reach2 = self.inner_reach * self.inner_reach if self.max_inner else 0.0
        base = self.max_entries

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if acc.k < self.max_entries:
                self.nbr[acc.k] = j
            acc.k += 1
            if rij.dot(rij) < reach2:
                self.nbr[base + acc.m] = j
                acc.m += 1
        return body

    @ti.kernel
    def _build(self) -> ti.i32:
        # count, scan, fill in one launch; the fill is skipped when the list is too short
        # (the owner grows it and builds again)
        for i in range(self.capacity):
            n = 0
            m = 0
            if self.state.kind[i] != REMOVED:
                acc = ti.Struct(n=0, m=0)
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_ALL,
                                             ti.static(self._count_body()), acc)
                n = acc.n
                m = acc.m
            self.count[i] = n
            if ti.static(self.max_inner):
                self.icount[i] = m
        exclusive_scan(self.count, self.start, self.block_sum, self.capacity)
        if ti.static(self.max_inner):
            exclusive_scan(self.icount, self.istart, self.block_sum, self.capacity)
        for i in range(self.capacity):
            self.x_ref[i] = self.state.x[i]
            fits = self.start[self.capacity] <= self.max_entries
            if ti.static(self.max_inner):
                fits = fits and self.istart[self.capacity] <= self.max_inner
            if self.state.kind[i] != REMOVED and fits:
                # (the inner section in the same order, each pair within its reach)
                m0 = 0
                if ti.static(self.max_inner):
                    m0 = self.istart[i]
                acc = ti.Struct(k=self.start[i], m=m0)
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_ALL,
                                             ti.static(self._fill_body()), acc)
        if ti.static(self.max_inner):
            self.inner_need[None] = self.istart[self.capacity]
        return self.start[self.capacity]

    def build(self) -> int:
        """Rebuild from the grid; returns the entries needed (> max_entries: not filled), and
        leaves the inner section's in ``inner_needed`` (> max_inner: neither is filled)."""
        need = int(self._build())
        self.inner_needed = int(self.inner_need[None]) if self.max_inner else 0
        return need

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
        """Same contract as :meth:`NeighbourGrid.for_each_neighbour`; ``re <= radius``.  A
        radius within ``inner_radius`` walks the inner section (same pairs, fewer entries)."""
        k0 = self.start[i]
        k1 = self.start[i + 1]
        if ti.static(self.max_inner):
            if re <= self.inner_radius:
                k0 = self.max_entries + self.istart[i]
                k1 = self.max_entries + self.istart[i + 1]
        for k in range(k0, k1):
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

