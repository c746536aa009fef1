"""Verlet neighbour list: the neighbours of every particle within one radius.

Built from the grid with radius ``re_max + skin`` and reused, step after step, by every
operator (viscosity, collision, number density, free surface, PPE source and rows, pressure
gradient) through the same ``for_each_neighbour`` interface as the grid, so the
operators do not know which one they get.  Each visit tests the exact radius at the current
positions, so the result is the same as a fresh search as long as no pair has closed in by
more than the skin: the owner rebuilds once some particle has moved ``skin/2`` since the
last build (:meth:`NeighbourList.max_move`; Verlet 1967, Phys. Rev. 159; Allen &
Tildesley, Computer Simulation of Liquids, §5.3).  It saves scanning the 3^d cell block
(in 2D about three candidates per real neighbour) in every operator, and the rebuild itself
on most steps.

Entries are stored in the grid's visiting order (cells in a fixed order, ids sorted within
each cell), so sums over the list are reproducible run after run.  Rows have a fixed width
(``max_entries`` over the particles), so one pass over the grid fills the list (a compressed
row layout needs a count pass and a scan first: the build is half the work, for the same
memory); ``build`` returns the entries needed (the widest row times the particles) and the
owner grows the list when a row overflows.

With ``inner_radius`` the list also keeps, in a second section, the pairs within
``inner_radius + skin``: operators of radius at most ``inner_radius`` (number density,
gradient, divergence, collision, shifting at 2.1 l0) walk that one, (2.4/3.4)^d of the entries
in the default (half in 2D, a third in 3D), and the Laplacian's 3.1 l0 the whole list.
"""
import taichi as ti

from .. import backend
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
        self.serial_small = backend.serial_loops(state.capacity)
        self.radius = float(radius)
        self.inner_radius = float(inner_radius)
        self.inner_reach = float(inner_reach)
        # fixed-width rows: particle i's entries are [i w, i w + count[i]), so one pass
        # fills them (no count pass and scan before it); the inner section likewise after
        # the whole list.  The room is the rows' (max_entries rounded to whole rows).
        self.width = max(int(max_entries) // self.capacity, 1)
        self.iwidth = max(int(max_inner) // self.capacity, 1) if inner_radius > 0.0 and max_inner else 0
        self.max_entries = self.width * self.capacity
        self.max_inner = self.iwidth * self.capacity
        fb = self._open_fields()
        self.count = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.count)
        self.nbr = ti.field(ti.i32)
        fb.dense(ti.i, self.max_entries + self.max_inner).place(self.nbr)
        self.widest = ti.field(ti.i32)
        fb.place(self.widest)
        if self.max_inner:
            self.icount = ti.field(ti.i32)
            fb.dense(ti.i, self.capacity).place(self.icount)
            self.iwidest = ti.field(ti.i32)
            fb.place(self.iwidest)
        self.inner_needed = 0
        self.x_ref = ti.Vector.field(self.dim, float)
        fb.dense(ti.i, self.capacity).place(self.x_ref)
        self.moved = ti.field(float)
        fb.place(self.moved)
        self._close_fields()

    def _fill_body(self):
        reach2 = self.inner_reach * self.inner_reach if self.max_inner else 0.0
        inner0 = self.max_entries

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if acc.n < self.width:
                self.nbr[i * self.width + acc.n] = j
            acc.n += 1
            if ti.static(self.max_inner):
                if rij.dot(rij) < reach2:
                    if acc.m < self.iwidth:
                        self.nbr[inner0 + i * self.iwidth + acc.m] = j
                    acc.m += 1
        return body

    @ti.kernel
    def _build(self):
        # one pass: each row filled up to its width and counted in full; the widest row
        # says whether the list was long enough (the owner grows it and builds again)
        self.widest[None] = 0
        if ti.static(self.max_inner):
            self.iwidest[None] = 0
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            self.x_ref[i] = self.state.x[i]
            acc = ti.Struct(n=0, m=0)
            if self.state.kind[i] != REMOVED:
                self.grid.for_each_neighbour(i, self.state.x[i], self.radius, M_ALL,
                                             ti.static(self._fill_body()), acc)
            self.count[i] = acc.n
            ti.atomic_max(self.widest[None], acc.n)
            if ti.static(self.max_inner):
                self.icount[i] = acc.m
                ti.atomic_max(self.iwidest[None], acc.m)

    def build(self) -> int:
        """Rebuild from the grid; returns the entries needed (the widest row times the
        particles: more than ``max_entries`` and the list is not usable), and leaves the
        inner section's in ``inner_needed`` (more than ``max_inner``: likewise)."""
        self._build()
        self.inner_needed = int(self.iwidest[None]) * self.capacity if self.max_inner else 0
        return int(self.widest[None]) * self.capacity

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
        k0 = i * self.width
        k1 = k0 + self.count[i]
        if ti.static(self.max_inner):
            if re <= self.inner_radius:
                k0 = self.max_entries + i * self.iwidth
                k1 = k0 + self.icount[i]
        for k in range(k0, k1):
            j = self.nbr[k]
            if (mask >> self.state.kind[j]) & 1:
                rij = self.state.x[j] - xi
                r2 = rij.dot(rij)
                if r2 < re * re and r2 > 0.0:
                    body(i, j, rij, ti.sqrt(r2), acc)

