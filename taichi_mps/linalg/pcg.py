"""Preconditioned conjugate gradients on Taichi fields, matrix-free.

The operator is any data-oriented object with (SPlisHSPlasH-style: a matvec and a diagonal):

* ``op.active[i]`` -- 1 where row i is an unknown, 0 elsewhere (those entries stay 0);
* ``op.diag[i]``   -- the diagonal of the operator (the Jacobi preconditioner);
* ``op.apply(x, i)`` -- a ``ti.func`` returning ``(A x)_i`` by a neighbour loop; entries
  of ``x`` at inactive rows are held at exactly 0, so it may read them;
* for preconditioners that read entries (``needs_entries``): ``op.has_entries`` and the
  ``ti.func`` accessors ``op.pair_entries(i) -> (k0, k1)``, ``op.entry_col(k) -> j`` and
  ``op.entry_coupling(k) -> -A_ij``.

``A`` must be symmetric positive definite on the active rows.

A preconditioner is an object (one module each: :mod:`.jacobi`, :mod:`.ssor`,
:mod:`.twolevel`) with ``prepare(op)`` (host, before a solve), the ``ti.func``s
``setup(op)`` (in the solve's first launch) and ``apply(op, r, z)``, and the flags
``refines`` and ``needs_entries``.  The PCG computes ``z = D^-1 r`` in its update loop, where
it is free; ``apply`` then replaces it (SSOR) or adds to it (two-level), and does nothing
for Jacobi (``refines = False``).  A new preconditioner is one new module.

The whole iteration runs on the device, and the convergence test is made there after every
iteration.  On the CPU backend every loop of the iteration runs serially (measured here,
dispatching a parallel task costs more than it saves, BENCHMARKS.md), so one launch runs the
iterations until convergence or ``max_it`` (``one_launch``).  Elsewhere one launch performs
``batch`` iterations (statically unrolled: each loop a parallel task), once converged the rest
of the batch leaves the iterate untouched, and the host reads a single flag per batch.  Dot
products are reduced in fixed chunks whose sums are added serially, so a solve gives the same
bits run after run whatever the thread schedule.
"""
from dataclasses import dataclass

import taichi as ti

from .. import backend
from .jacobi import Jacobi

_CHUNK = 256
# restarts from the true residual when the recursive one says converged; in f32 each gains a
# little near the attainable accuracy (a 240-unknown tank: 1.008e-5 after 3 against 1e-5 asked,
# met within 6), and a restart is rare and costs a few iterations
MAX_RESTARTS = 6


@dataclass
class SolveInfo:
    """Outcome of one solve: iterations, final relative residual |b - Ax| / |b|, converged."""

    iterations: int
    residual: float
    converged: bool


@ti.data_oriented
class PCG(backend.FieldOwner):
    """Workspace (r, z, d, q and scalars) for vectors of length ``capacity``."""

    def __init__(self, capacity: int, batch: int = 8, serial_matvec=None, preconditioner=None,
                 gpu_layout: bool = False):
        """``preconditioner``: an object as described in the module docstring (default
        :class:`~.jacobi.Jacobi`).  ``gpu_layout``: the GPU's loops (parallel, ``batch``
        iterations a launch) whatever the backend, so that the CPU tests check them."""
        self.pre = preconditioner if preconditioner is not None else Jacobi()
        self.preconditioner = self.pre.name
        self.capacity = int(capacity)
        self.batch = int(batch)
        self.nchunks = (self.capacity + _CHUNK - 1) // _CHUNK
        cpu = backend.current()["device_arch"] in ("x64", "arm64")
        self.serial_cheap = backend.serial_cheap_loops() and not gpu_layout
        # Measured on the 2-core machine (BENCHMARKS.md): a serial matvec beats the
        # parallel one at every size tried, 584 to 23,552 particles.
        self.serial_matvec = (cpu if serial_matvec is None else bool(serial_matvec)) and not gpu_layout
        # with every loop serial, a solve is one launch (the batch then only bounds nothing)
        self.one_launch = self.serial_matvec and self.serial_cheap
        fb = self._open_fields()
        self.r = ti.field(float)
        self.z = ti.field(float)
        self.d = ti.field(float)
        self.q = ti.field(float)
        fb.dense(ti.i, self.capacity).place(self.r, self.z, self.d, self.q)
        self.part_a = ti.field(float)
        self.part_b = ti.field(float)
        self.part_c = ti.field(float)
        fb.dense(ti.i, self.nchunks).place(self.part_a, self.part_b, self.part_c)
        self.rz = ti.field(float)
        self.rr = ti.field(float)
        self.bb = ti.field(float)
        self.target = ti.field(float)
        self.alpha = ti.field(float)
        self.beta = ti.field(float)
        self.it = ti.field(ti.i32)
        self.max_it = ti.field(ti.i32)
        self.done = ti.field(ti.i32)
        fb.place(self.rz, self.rr, self.bb, self.target, self.alpha, self.beta, self.it,
                 self.max_it, self.done)
        self._close_fields()

    @ti.func
    def _chunk(self, c):
        return c * _CHUNK, ti.min((c + 1) * _CHUNK, self.capacity)

    @ti.kernel
    def _start(self, op: ti.template(), x: ti.template(), b: ti.template(), tol: float, max_it: ti.i32):
        # inactive rows (Dirichlet, dummy, removed) hold exactly 0 before anything reads x
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if not op.active[i]:
                x[i] = 0.0
        ti.loop_config(serialize=self.serial_matvec)
        for c in range(self.nchunks):
            s_rz = 0.0
            s_rr = 0.0
            s_bb = 0.0
            lo, hi = self._chunk(c)
            for i in range(lo, hi):
                ri = 0.0
                zi = 0.0
                if op.active[i]:
                    ri = b[i] - op.apply(x, i)
                    zi = ri / op.diag[i]
                    s_bb += b[i] * b[i]
                self.r[i] = ri
                self.z[i] = zi
                self.d[i] = zi
                s_rz += ri * zi
                s_rr += ri * ri
            self.part_a[c] = s_rz
            self.part_b[c] = s_rr
            self.part_c[c] = s_bb
        if ti.static(self.pre.refines):
            self.pre.setup(op)
            self.pre.apply(op, self.r, self.z)
            ti.loop_config(serialize=self.serial_cheap)
            for c in range(self.nchunks):
                s_rz = 0.0
                lo, hi = self._chunk(c)
                for i in range(lo, hi):
                    self.d[i] = self.z[i]
                    s_rz += self.r[i] * self.z[i]
                self.part_a[c] = s_rz
        ti.loop_config(serialize=True)
        for _ in range(1):
            a = 0.0
            r = 0.0
            bb = 0.0
            for c in range(self.nchunks):
                a += self.part_a[c]
                r += self.part_b[c]
                bb += self.part_c[c]
            self.rz[None] = a
            self.rr[None] = r
            self.bb[None] = bb
            self.target[None] = tol * tol * bb
            self.it[None] = 0
            self.max_it[None] = max_it
            self.done[None] = 1 if (r <= tol * tol * bb or max_it <= 0) else 0

    @ti.kernel
    def _iterate(self, op: ti.template(), x: ti.template()):
        if ti.static(self.one_launch):
            # every loop of an iteration is serial here: run them all, to convergence or
            # max_it, in one serial task (no unrolled copies, no read per batch)
            ti.loop_config(serialize=True)
            for _ in range(1):
                for _k in range(self.max_it[None]):
                    if not self.done[None]:
                        self._iteration(op, x)
        else:
            for _k in ti.static(range(self.batch)):
                self._iteration(op, x)

    @ti.func
    def _iteration(self, op: ti.template(), x: ti.template()):
        """One PCG iteration; once ``done`` it changes nothing."""
        # q = A d and d.q
        ti.loop_config(serialize=self.serial_matvec)
        for c in range(self.nchunks):
            if not self.done[None]:
                s = 0.0
                lo, hi = self._chunk(c)
                for i in range(lo, hi):
                    qi = 0.0
                    if op.active[i]:
                        qi = op.apply(self.d, i)
                    self.q[i] = qi
                    s += self.d[i] * qi
                self.part_a[c] = s
        ti.loop_config(serialize=True)
        for _ in range(1):
            if not self.done[None]:
                dq = 0.0
                for c in range(self.nchunks):
                    dq += self.part_a[c]
                self.alpha[None] = self.rz[None] / dq if dq > 0.0 else 0.0
        # x += alpha d, r -= alpha q, z = M^-1 r, and r.z, r.r
        ti.loop_config(serialize=self.serial_cheap)
        for c in range(self.nchunks):
            if not self.done[None]:
                alpha = self.alpha[None]
                s_rz = 0.0
                s_rr = 0.0
                lo, hi = self._chunk(c)
                for i in range(lo, hi):
                    if op.active[i]:
                        x[i] += alpha * self.d[i]
                        ri = self.r[i] - alpha * self.q[i]
                        zi = ri / op.diag[i]
                        self.r[i] = ri
                        self.z[i] = zi
                        s_rz += ri * zi
                        s_rr += ri * ri
                self.part_a[c] = s_rz
                self.part_b[c] = s_rr
        if ti.static(self.pre.refines):
            # z = M^-1 r replaces (SSOR) or adds to (two-level) the Jacobi z above, and
            # r.z with it
            if not self.done[None]:
                self.pre.apply(op, self.r, self.z)
            ti.loop_config(serialize=self.serial_cheap)
            for c in range(self.nchunks):
                if not self.done[None]:
                    s_rz = 0.0
                    lo, hi = self._chunk(c)
                    for i in range(lo, hi):
                        s_rz += self.r[i] * self.z[i]
                    self.part_a[c] = s_rz
        ti.loop_config(serialize=True)
        for _ in range(1):
            if not self.done[None]:
                a = 0.0
                r = 0.0
                for c in range(self.nchunks):
                    a += self.part_a[c]
                    r += self.part_b[c]
                self.beta[None] = a / self.rz[None] if self.rz[None] > 0.0 else 0.0
                self.rz[None] = a
                self.rr[None] = r
                self.it[None] += 1
                if r <= self.target[None] or self.it[None] >= self.max_it[None]:
                    self.done[None] = 1
        # d = z + beta d (harmless once done: d is not used again)
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            self.d[i] = self.z[i] + self.beta[None] * self.d[i]

    @ti.kernel
    def _true_residual(self, op: ti.template(), x: ti.template(), b: ti.template()) -> float:
        """|b - A x|^2 over the active rows, in fixed chunks (deterministic)."""
        ti.loop_config(serialize=self.serial_matvec)
        for c in range(self.nchunks):
            s = 0.0
            lo, hi = self._chunk(c)
            for i in range(lo, hi):
                if op.active[i]:
                    ri = b[i] - op.apply(x, i)
                    s += ri * ri
            self.part_b[c] = s
        ti.loop_config(serialize=True)
        for _ in range(1):
            acc = 0.0
            for c in range(self.nchunks):
                acc += self.part_b[c]
            self.rr[None] = acc
        return self.rr[None]

    def solve(self, op, x, b, tol: float, max_iter: int) -> SolveInfo:
        """Solve ``A x = b`` on ``op.active`` rows, starting from ``x`` (warm start).

        Stops when the true residual ``|b - A x| <= tol |b|`` or after ``max_iter``
        iterations: when the recursive residual says converged, one matvec checks the true
        one (in f32 they part: 1e-6 asked, 1.14e-6 measured), and CG restarts from it if
        it is still too large.  A zero right-hand side gives ``x = 0``.  The
        preconditioner's ``prepare`` runs first and may raise (the two-level one's
        :class:`~.twolevel.CoarseStorageShort`, before ``x`` is touched): the owner then
        makes a larger one and a new PCG, and solves again.
        """
        if self.pre.needs_entries and not getattr(op, "has_entries", False):
            raise ValueError(f"the {self.pre.name} preconditioner needs an operator with stored entries")
        self.pre.prepare(op)
        self._start(op, x, b, tol, max_iter)
        bb = float(self.bb[None])
        if bb == 0.0:
            x.fill(0)
            return SolveInfo(0, 0.0, True)
        total = 0
        target = float(self.target[None])
        restarts = 0
        while True:
            while not self.done[None]:
                self._iterate(op, x)
            total += int(self.it[None])
            rr = float(self._true_residual(op, x, b))
            # at most MAX_RESTARTS restarts: past the precision's attainable accuracy more
            # iterations do not lower the true residual, and the solve is reported unconverged
            if rr <= target or total >= max_iter or restarts >= MAX_RESTARTS:
                break
            restarts += 1
            self._start(op, x, b, tol, max_iter - total)  # restart from the true residual
        return SolveInfo(total, (max(rr, 0.0) / bb) ** 0.5, bool(rr <= target))
