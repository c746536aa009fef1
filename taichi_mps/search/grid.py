"""Uniform-grid neighbour search (grid hashing by counting sort), 2D and 3D in one code path.

Every build: count particles per cell, exclusive prefix sum (a two-level scan that runs on
every backend, including the CPU where Taichi's ``PrefixSumExecutor`` does not), scatter
particle ids, then sort each cell's ids so that neighbour sums are taken in a fixed order
(bitwise-reproducible results run after run, whatever the thread schedule).

The grid box is the simulation domain: a particle found outside it, or with a non-finite
position, is marked ``REMOVED`` and counted, never indexed.  ``for_each_neighbour`` visits
the 3^d block of cells around a particle, so the cell size must be at least the largest
radius any operator uses; this is checked when the grid is made.
"""

import math
from typing import Optional

import numpy as np
import taichi as ti

from .. import backend
from .scan import BLOCK as _SCAN_BLOCK
from .scan import exclusive_scan
from ..state import REMOVED, ParticleState


@ti.data_oriented
class NeighbourGrid(backend.FieldOwner):
    """Counting-sort cell list over the box ``[lo, hi)`` with cells of side >= ``cell_size``.

    ``max_cells`` reserves room so that :meth:`set_box` can change the box later without
    reallocating (the point-cloud operator API reuses one grid for many clouds).
    """

    def __init__(self, state: ParticleState, lo, hi, cell_size: float, max_cells: Optional[int] = None):
        self.state = state
        self.dim = state.dim
        self.capacity = state.capacity
        self.serial_small = backend.serial_loops(state.capacity)
        ncell = self._cells_for(lo, hi, cell_size)
        total = int(np.prod(ncell))
        self.max_cells = int(max(total, max_cells or 0))
        self.nblocks = (self.max_cells + _SCAN_BLOCK - 1) // _SCAN_BLOCK
        fb = self._open_fields()
        self.lo = ti.Vector.field(self.dim, float)
        self.inv_h = ti.field(float)
        self.ncell = ti.Vector.field(self.dim, ti.i32)
        self.ncell_total = ti.field(ti.i32)
        self.removed_now = ti.field(ti.i32)
        self.removed_total = ti.field(ti.i32)
        fb.place(self.lo, self.inv_h, self.ncell, self.ncell_total, self.removed_now, self.removed_total)
        self.cell_count = ti.field(ti.i32)
        self.cell_start = ti.field(ti.i32)
        fb.dense(ti.i, self.max_cells).place(self.cell_count)
        fb.dense(ti.i, self.max_cells + 1).place(self.cell_start)
        self.block_sum = ti.field(ti.i32)
        fb.dense(ti.i, self.nblocks).place(self.block_sum)
        self.cell_of = ti.field(ti.i32)
        self.sorted_ids = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.cell_of, self.sorted_ids)
        self._close_fields()
        self.set_box(lo, hi, cell_size)

    def _cells_for(self, lo, hi, cell_size):
        lo = np.asarray(lo, np.float64).reshape(-1)
        hi = np.asarray(hi, np.float64).reshape(-1)
        if lo.shape != (self.dim,) or hi.shape != (self.dim,):
            raise ValueError(f"domain bounds must have {self.dim} components")
        if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
            raise ValueError(f"domain box must satisfy lo < hi, got lo={lo}, hi={hi}")
        if not (cell_size > 0 and math.isfinite(cell_size)):
            raise ValueError(f"cell size must be positive, got {cell_size}")
        return np.maximum(1, np.ceil((hi - lo) / cell_size).astype(np.int64))

    def set_box(self, lo, hi, cell_size: float):
        """Set the domain box and cell size (cells are exactly ``cell_size`` wide)."""
        ncell = self._cells_for(lo, hi, cell_size)
        total = int(np.prod(ncell))
        if total > self.max_cells:
            raise ValueError(f"box needs {total} cells, grid was made for {self.max_cells}")
        self.cell_size = float(cell_size)
        self.box_lo = np.asarray(lo, np.float64).reshape(-1)
        self.box_hi = self.box_lo + ncell * cell_size
        self.lo.from_numpy(self.box_lo.astype(backend.np_real()))
        self.inv_h[None] = 1.0 / cell_size
        self.ncell.from_numpy(ncell.astype(np.int32))
        self.ncell_total[None] = total
        self.removed_total[None] = 0

    # ---- building -----------------------------------------------------------------------
    @ti.func
    def flat(self, c):
        idx = c[self.dim - 1]
        for k in ti.static(range(self.dim - 2, -1, -1)):
            idx = idx * self.ncell[None][k] + c[k]
        return idx

    @ti.func
    def unflat(self, c):
        """Integer cell coordinates of flat cell index ``c`` (the inverse of ``flat``)."""
        cc = ti.Vector.zero(ti.i32, self.dim)
        rest = c
        for k in ti.static(range(self.dim)):
            cc[k] = rest % self.ncell[None][k]
            rest = rest // self.ncell[None][k]
        return cc

    @ti.func
    def in_box(self, cc):
        """Whether integer cell coordinates ``cc`` name a cell of the grid."""
        ok = True
        for k in ti.static(range(self.dim)):
            if cc[k] < 0 or cc[k] >= self.ncell[None][k]:
                ok = False
        return ok

    @ti.func
    def cell_coords(self, xi):
        """Integer cell coordinates of a position, and whether they lie inside the box."""
        f = (xi - self.lo[None]) * self.inv_h[None]
        inside = True
        for k in ti.static(range(self.dim)):
            # written so that NaN compares false and ends up outside
            if not (f[k] >= 0.0 and f[k] < ti.cast(self.ncell[None][k], float)):
                inside = False
        c = ti.Vector.zero(ti.i32, self.dim)
        if inside:
            c = ti.cast(ti.floor(f), ti.i32)
        return c, inside

    @ti.kernel
    def _build(self) -> ti.i32:
        # count per cell, scan, scatter, sort within cells: one launch (the loops run in
        # order, each a barrier for the next)
        self.removed_now[None] = 0
        ti.loop_config(serialize=self.serial_small)
        for c in range(self.ncell_total[None]):
            self.cell_count[c] = 0
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            cell = -1
            if self.state.kind[i] != REMOVED:
                c, inside = self.cell_coords(self.state.x[i])
                if inside:
                    cell = self.flat(c)
                    ti.atomic_add(self.cell_count[cell], 1)
                else:
                    self.state.kind[i] = REMOVED
                    ti.atomic_add(self.removed_now[None], 1)
            self.cell_of[i] = cell
        exclusive_scan(self.cell_count, self.cell_start, self.block_sum, self.ncell_total[None], self.serial_small)
        ti.loop_config(serialize=self.serial_small)
        for c in range(self.ncell_total[None]):
            self.cell_count[c] = 0  # reused as the scatter cursor
        self.removed_total[None] += self.removed_now[None]
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            c = self.cell_of[i]
            if c >= 0:
                slot = ti.atomic_add(self.cell_count[c], 1)
                self.sorted_ids[self.cell_start[c] + slot] = i
        # The scatter order depends on the thread schedule; sorting ids within each cell
        # makes every neighbour sum run in a fixed order.
        ti.loop_config(serialize=self.serial_small)
        for c in range(self.ncell_total[None]):
            a = self.cell_start[c]
            b = self.cell_start[c + 1]
            for k in range(a + 1, b):
                key = self.sorted_ids[k]
                m = k - 1
                while m >= a and self.sorted_ids[m] > key:
                    self.sorted_ids[m + 1] = self.sorted_ids[m]
                    m -= 1
                self.sorted_ids[m + 1] = key
        return self.removed_now[None]

    def build(self) -> int:
        """Rebuild the cell lists from the state's positions; returns particles removed now."""
        return int(self._build())

    # ---- neighbour iteration -------------------------------------------------------------
    @ti.func
    def for_each_neighbour(self, i, xi, re, mask: ti.template(), body: ti.template(), acc: ti.template()):
        """Call ``body(i, j, rij, r, acc)`` for every j != i with ``0 < r < re``.

        ``rij = x_j - x_i``.  Only particles whose kind bit is set in ``mask`` are visited;
        ``REMOVED`` particles never are.  ``re`` must not exceed the cell size.
        """
        c0, inside = self.cell_coords(xi)
        if inside:
            for off in ti.grouped(ti.ndrange(*(((-1, 2),) * self.dim))):
                cc = c0 + off
                if self.in_box(cc):
                    c = self.flat(cc)
                    for s in range(self.cell_start[c], self.cell_start[c + 1]):
                        j = self.sorted_ids[s]
                        if j != i and (mask >> self.state.kind[j]) & 1:
                            rij = self.state.x[j] - xi
                            r2 = rij.dot(rij)
                            if r2 < re * re and r2 > 0.0:
                                body(i, j, rij, ti.sqrt(r2), acc)
