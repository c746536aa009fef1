"""Two-level coarse correction for the PCG: aggregation on the neighbour grid's cells.

The preconditioner (``numerics.preconditioner = "twolevel"``) is the additive two-level one

    M^-1 = D^-1 + Z E^-1 Z^T,        E = Z^T A Z

(Nicolaides 1987, SIAM J. Numer. Anal. 24; Tang, Nabben, Vuik & Erlangga 2009,
J. Sci. Comput. 39, "AD" variant), with ``Z`` the piecewise-constant indicator of the
aggregates.  The aggregates are the cells of the neighbour grid (side ``re_max``, about
9 particles in 2D, 30 in 3D) that hold at least one unknown.  Because every operator
stencil reaches only adjacent cells, ``E`` is a 3^d-point matrix on the cell lattice;
ordered by flat cell index it is banded, and it is factorised exactly by a banded Cholesky
once per solve.  The coarse space removes the smooth error modes that make Jacobi-PCG's
iterations grow as N^(1/d); measured on the MPS-Basic dam break the iteration count is
flat in N (BENCHMARKS.md).

Everything runs serially (the factorisation is sequential by nature): a preconditioner
for the CPU backend.  The band takes ``n_coarse * (bandwidth + 1)`` entries; the owner
reads the need from :meth:`TwoLevel.prepare` (raised as :class:`CoarseStorageShort`) and
grows the storage when it is short.

As a preconditioner of :class:`~taichi_mps.linalg.pcg.PCG`: ``prepare`` numbers the
aggregates before a solve, ``setup`` assembles and factorises ``E`` in the solve's first
launch, ``apply`` adds ``Z E^-1 Z^T r`` to the Jacobi ``z``.
"""
import taichi as ti

from .. import backend


class CoarseStorageShort(RuntimeError):
    """The two-level preconditioner's band storage is too small for this system."""

    def __init__(self, need: int):
        super().__init__(f"coarse band needs {need} entries")
        self.need = int(need)


@ti.data_oriented
class TwoLevel(backend.FieldOwner):
    name = "twolevel"
    refines = True
    needs_entries = True

    def __init__(self, grid, capacity: int, band_entries: int):
        self.grid = grid
        self.dim = grid.dim
        self.capacity = int(capacity)
        self.max_coarse = int(min(grid.max_cells, capacity))
        self.band_entries = int(max(band_entries, 1))
        fb = self._open_fields()
        self.cmap = ti.field(ti.i32)
        fb.dense(ti.i, grid.max_cells).place(self.cmap)
        self.ccell = ti.field(ti.i32)
        self.rc = ti.field(float)
        fb.dense(ti.i, self.max_coarse).place(self.ccell, self.rc)
        self.band = ti.field(float)
        fb.dense(ti.i, self.band_entries).place(self.band)
        self.nc = ti.field(ti.i32)
        self.bw = ti.field(ti.i32)
        self.ok = ti.field(ti.i32)
        fb.place(self.nc, self.bw, self.ok)
        self._close_fields()

    # ---- the aggregates ------------------------------------------------------------------
    def prepare(self, op):
        """Number the aggregates for this system; raises :class:`CoarseStorageShort`
        (before anything else is touched) when the band storage is too small."""
        need = int(self._number_cells(op))
        if need > self.band_entries:
            raise CoarseStorageShort(need)

    @ti.kernel
    def _number_cells(self, op: ti.template()) -> ti.i32:
        """Number the cells holding an unknown and find the bandwidth of ``E``; returns
        the band entries needed.

        Cells are numbered along the axes of their bounding box from the shortest
        (fastest) to the longest (slowest), so the band is one row (2D) or one plane (3D)
        across the narrow directions: a dam break spreading along the floor orders by
        height first.  The factorisation costs n * bw^2."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            big = 1 << 30
            lo = ti.Vector([big] * self.dim)
            hi = ti.Vector([-1] * self.dim)
            for c in range(self.grid.ncell_total[None]):
                has = 0
                for s in range(self.grid.cell_start[c], self.grid.cell_start[c + 1]):
                    if op.active[self.grid.sorted_ids[s]]:
                        has = 1
                self.cmap[c] = has - 1  # 0: to be numbered (each cell is visited once), -1: none
                if has:
                    cc = self.grid.unflat(c)
                    lo = ti.min(lo, cc)
                    hi = ti.max(hi, cc)
            ext = ti.max(hi - lo + 1, 0)
            # stride of axis k: the product of the extents of the axes ordered before it
            # (shorter, or as long and of lower index)
            stride = ti.Vector([1] * self.dim)
            for k in ti.static(range(self.dim)):
                for m in ti.static(range(self.dim)):
                    if ti.static(m != k):
                        if ext[m] < ext[k] or (ext[m] == ext[k] and m < k):
                            stride[k] *= ext[m]
            volume = 1
            for k in ti.static(range(self.dim)):
                volume *= ext[k]
            n = 0
            for t in range(volume):
                cc = ti.Vector.zero(ti.i32, self.dim)
                for k in ti.static(range(self.dim)):
                    cc[k] = lo[k] + (t // stride[k]) % ext[k]
                c = self.grid.flat(cc)
                if self.cmap[c] == 0:
                    self.cmap[c] = n
                    self.ccell[n] = c
                    n += 1
            bw = 0
            for row in range(n):
                c0 = self.grid.unflat(self.ccell[row])
                lowest = row
                for off in ti.grouped(ti.ndrange(*(((-1, 2),) * self.dim))):
                    cc = c0 + off
                    if self.grid.in_box(cc):
                        m = self.cmap[self.grid.flat(cc)]
                        if m >= 0:
                            lowest = ti.min(lowest, m)
                bw = ti.max(bw, row - lowest)
            self.nc[None] = n
            self.bw[None] = bw
        return self.nc[None] * (self.bw[None] + 1)

    @ti.func
    def _base(self, row, bw):
        # band storage of the lower triangle, row-major, bw + 1 entries a row: entry
        # (row, col) at row * (bw + 1) + (col - row + bw) = _base(row) + col
        return row * bw + bw

    @ti.func
    def _dot(self, f: ti.template(), a, g: ti.template(), b, lo, hi):
        """sum_{k in [lo, hi)} f[a + k] g[b + k], four partial sums (one accumulator makes
        the loop latency-bound)."""
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        k = lo
        while k + 3 < hi:
            s0 += f[a + k] * g[b + k]
            s1 += f[a + k + 1] * g[b + k + 1]
            s2 += f[a + k + 2] * g[b + k + 2]
            s3 += f[a + k + 3] * g[b + k + 3]
            k += 4
        while k < hi:
            s0 += f[a + k] * g[b + k]
            k += 1
        return (s0 + s1) + (s2 + s3)

    # ---- E = Z^T A Z and its Cholesky factor ---------------------------------------------
    @ti.func
    def setup(self, op: ti.template()):
        """Assemble ``E_IJ = sum_{i in I, j in J} A_ij`` (lower band) from the operator's
        diagonal and stored pair weights, then factorise ``E = L L^T`` in place (banded
        Cholesky, left-looking; Golub & Van Loan, Matrix Computations, 4th ed., §4.3.5)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            n = self.nc[None]
            bw = self.bw[None]
            for e in range(n * (bw + 1)):
                self.band[e] = 0.0
            for row in range(n):
                c = self.ccell[row]
                for s in range(self.grid.cell_start[c], self.grid.cell_start[c + 1]):
                    i = self.grid.sorted_ids[s]
                    if op.active[i]:
                        self.band[self._base(row, bw) + row] += op.diag[i]
                        k0, k1 = op.pair_entries(i)
                        for k in range(k0, k1):
                            j = op.entry_col(k)
                            # a column made Dirichlet after the entries were stored (a pinned
                            # row) is no longer in A: E = Z^T A Z of the rows as they are now
                            if op.active[j]:
                                col = self.cmap[self.grid.cell_of[j]]
                                if col <= row:
                                    self.band[self._base(row, bw) + col] -= op.entry_coupling(k)
            ok = 1
            for row in range(n):
                base_r = self._base(row, bw)
                k_lo = ti.max(0, row - bw)
                for col in range(k_lo, row + 1):
                    base_c = self._base(col, bw)
                    s = self.band[base_r + col] - self._dot(self.band, base_r, self.band, base_c,
                                                                    ti.max(k_lo, col - bw), col)
                    if col == row:
                        if s > 0.0:
                            self.band[base_r + row] = ti.sqrt(s)
                        else:
                            ok = 0
                            self.band[base_r + row] = 1.0
                    else:
                        self.band[base_r + col] = s / self.band[base_c + col]
            # E is SPD whenever A is; a failed pivot (round-off on a near-singular E)
            # turns the correction off for this solve, leaving plain Jacobi
            self.ok[None] = ok

    # ---- z += Z E^-1 Z^T r ---------------------------------------------------------------
    @ti.func
    def apply(self, op: ti.template(), r: ti.template(), z: ti.template()):
        """z += Z E^-1 Z^T r (added to the Jacobi z the PCG computed)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            if self.ok[None]:
                n = self.nc[None]
                bw = self.bw[None]
                for row in range(n):
                    c = self.ccell[row]
                    s = 0.0
                    for t in range(self.grid.cell_start[c], self.grid.cell_start[c + 1]):
                        i = self.grid.sorted_ids[t]
                        if op.active[i]:
                            s += r[i]
                    # forward substitution L y = Z^T r, fused with the restriction
                    base_r = self._base(row, bw)
                    s -= self._dot(self.band, base_r, self.rc, 0, ti.max(0, row - bw), row)
                    self.rc[row] = s / self.band[base_r + row]
                # back substitution L^T x = y by columns of L^T (rows of L): contiguous
                # reads and independent updates
                for t in range(n):
                    row = n - 1 - t
                    base_r = self._base(row, bw)
                    xr = self.rc[row] / self.band[base_r + row]
                    self.rc[row] = xr
                    for k in range(ti.max(0, row - bw), row):
                        self.rc[k] -= self.band[base_r + k] * xr
                for i in range(self.capacity):
                    if op.active[i]:
                        z[i] += self.rc[self.cmap[self.grid.cell_of[i]]]
