"""The pressure Poisson equation (PPE): free surface, source term, matrix-free operator.

Discretisation (Koshizuka & Oka 1996; Iribe & Nakaza eq. (2)): with ``c = 2d/(lambda n0)``
(Laplacian radius), the equation ``lap p = b`` becomes, for every unknown row i,

    (A p)_i = c [ (sum_{j in S} w_ij) p_i - sum_{j in U} w_ij p_j ] + alpha rho/dt^2 p_i = -b_i

where S are the fluid and wall neighbours (dummies never take part) and U those of them
that are unknowns; free-surface neighbours are Dirichlet rows and appear only on the
diagonal: ``p = 0`` (Koshizuka & Oka 1996), or with ``surface_pressure = "hydrostatic"`` the
still-water value half a spacing inside the surface, p_s = rho max(0, -g . n) l0/2, or with
``"extrapolated"`` min(that, max(0, -n . grad p) l0/2) with grad p the corrected gradient of the
last step's pressure (Euler: grad p = rho (g - Du/Dt); 0 at the first step); their
known contributions c w_ij p_s,j move to the right-hand side (A unchanged).  ``A`` is
symmetric, and positive definite once every connected cluster of unknowns touches a Dirichlet row: clusters that do not (an enclosed pocket, a closed box)
get their highest-id particle pinned to ``p = 0`` (:meth:`PressureSystem.anchor`).

Source terms ``b`` (``n*``, ``u*`` after the explicit step):

* ``pnd``        (eq. (8)/(21)):  b = -gamma rho/dt^2 (n* - n0)/n0  (with ``pnd_kernel =
  "wendland"``, n* and n0 are Wendland's smooth density at re_lap, :mod:`~taichi_mps.mps.weights`)
* ``divergence`` (eq. (22)):      b = rho/dt div u*   (standard or corrected divergence)
* ``mixed`` (Tanaka & Masunaga 2010, J. Comput. Phys. 229):
  b = rho/dt div u* - gamma rho/dt^2 (n* - n0)/n0  with a small gamma.
* ``hs`` (higher-order source, Khayyer & Gotoh 2009, Coastal Eng. 56, eq. 19):
  b = -rho/(n0 dt) Dn/Dt,  Dn/Dt = -sum_j re (r_ij . u*_ij)/|r_ij|^3 (the exact rate of n*)
* ``ecs`` (HS + error-compensating source, Khayyer & Gotoh 2011, J. Comput. Phys. 230, eqs.
  23-25): b = -rho/(n0 dt) (1 + |e|) Dn/Dt - |dt Dn/Dt / n0| rho/dt^2 e,  e = (n* - n0)/n0:
  the pnd term switched on in proportion to the rate of compression, the rate term
  reinforced in proportion to the density error (both taken at r*, u*).
"""
import taichi as ti

from .. import backend
from ..mps import operators
from ..state import FLUID, M_ALL, M_SOLVE, WALL
from ..mps.weights import weight
from ..search.scan import BLOCK, exclusive_scan

# reach sweeps per launch in the anchoring: ordinary flows reach the fixed point in 2-3 sweeps,
# so one launch and one read a step instead of one of each per sweep
REACH_SWEEPS = 4


@ti.data_oriented
class PressureSystem(backend.FieldOwner):
    """PPE rows of one state: ``active``, ``diag``, ``rhs``, ``surface`` and the matvec.

    The operator interface the PCG and its preconditioners use: ``active[i]``, ``diag[i]``,
    ``apply(x, i)`` (``(A x)_i``), and with stored pair weights (``has_entries``) the
    entries ``pair_entries(i)``, ``entry_col(k)``, ``entry_coupling(k)``."""

    def __init__(self, state, grid, nb, p, store_weights=True, max_pairs=0):
        """``p`` is a :class:`SolverParams`; ``nb`` the neighbour structure the operators
        use (the per-step list, or the grid itself); ``grid`` orders the anchoring sweeps.

        With ``store_weights`` the Laplacian weight of every (unknown, unknown) pair within
        the Laplacian radius is kept, with its column, in a compact row-wise store of room
        ``max_pairs`` (filled by :meth:`mark_rows` each step), so each CG matvec is a
        gather-multiply over contiguous entries; without, the weights are recomputed from
        positions at every matvec (less memory: 3D at scale)."""
        self.state = state
        self.grid = grid
        self.nb = nb
        self.serial_cheap = backend.serial_cheap_loops()
        self.serial_small = backend.serial_loops(state.capacity)
        self.store_weights = bool(store_weights) and hasattr(nb, "nbr")
        self.has_entries = self.store_weights
        self.dim = state.dim
        self.capacity = state.capacity
        self.re_lap = p.re_lap
        self.re_nd = p.re_nd
        self.re_grad = p.re_grad
        self.n0_nd = p.n0_nd
        self.n0_grad = p.n0_grad
        self.lap_coef = 2.0 * self.dim / (p.lam_lap * p.n0_lap)
        self.beta_n0 = p.beta * p.n0_nd
        self.cone = p.surface_cone
        # within the neighbour list's reach (re_max) whatever the radii
        self.cone_h = min(operators.CONE_H_RATIO * p.l0, 0.5 * p.re_max)
        self.rho = p.rho
        self.compressibility = p.compressibility
        self.guard = p.guard
        self.smooth_pnd = p.pnd_kernel == "wendland"
        # the Dirichlet value of a free-surface row (surface_pressure): 0, rho (-g . n) l0/2 or less
        self.surface_head = p.surface_pressure != "zero"
        # "extrapolated": the last step's pressure gradient at the surface instead of rho g (Euler:
        # grad p = rho (g - Du/Dt), so an accelerating surface gets less than the still value)
        self.extrapolate = p.surface_pressure == "extrapolated"
        self.force_corrected = p.pressure_gradient == "corrected"
        self.force_support = p.force_support
        self.gravity = ti.Vector(list(p.gravity))
        self.half_l0 = 0.5 * p.l0
        self.n0_smooth = p.n0_smooth if self.smooth_pnd else 0.0
        fb = self._open_fields()
        self.active = ti.field(ti.i32)
        self.surface = ti.field(ti.i32)
        self.diag = ti.field(float)
        self.rhs = ti.field(float)
        self.label = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.active, self.surface, self.diag, self.rhs, self.label)
        if self.surface_head:
            self.p_surface = ti.field(float)
            # c sum_{j Dirichlet} w_ij p_s,j of each unknown row, summed by mark_rows' diagonal pass
            self.rhs_surface = ti.field(float)
            fb.dense(ti.i, self.capacity).place(self.p_surface, self.rhs_surface)
        self.changed = ti.field(ti.i32)
        fb.place(self.changed)
        self.max_pairs = int(max(max_pairs, 1)) if self.store_weights else 0
        if self.store_weights:
            # row i's entries are [pstart[i], pstart[i+1]): column pcol, weight w_pair
            self.pcol = ti.field(ti.i32)
            self.w_pair = ti.field(float)
            # two arrays, not one of (i32, real) pairs: a pair would be padded to 16 bytes
            fb.dense(ti.i, self.max_pairs).place(self.pcol)
            fb.dense(ti.i, self.max_pairs).place(self.w_pair)
            self.n_pair = ti.field(ti.i32)
            fb.dense(ti.i, self.capacity).place(self.n_pair)
            self.pstart = ti.field(ti.i32)
            fb.dense(ti.i, self.capacity + 1).place(self.pstart)
            self.block_sum = ti.field(ti.i32)
            fb.dense(ti.i, (self.capacity + BLOCK) // BLOCK + 1).place(self.block_sum)
        self._close_fields()

    # ---- free surface and diagonal -------------------------------------------------------
    def mark_rows(self, dt: float) -> int:
        """Free surface (n*_i < beta n0; with ``surface_cone`` only where the scan cone of
        Marrone et al. 2010 is empty), the operator diagonal and, with stored weights, the
        pair store.  Returns the pair entries the rows need: more than ``max_pairs`` and
        the store is not filled (the owner makes a larger one and marks again)."""
        return int(self._mark_rows(dt))

    @ti.kernel
    def _mark_rows(self, dt: float) -> ti.i32:
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            k = self.state.kind[i]
            act = 0
            surf = 0
            nrm = ti.Vector.zero(float, self.dim)
            if k == FLUID or k == WALL:
                surf = 0
                if self.state.n[i] < self.beta_n0:
                    surf = 1
                if ti.static(self.cone):
                    if k == FLUID and surf == 1:
                        lam, empty, nrm = operators.scan_cone(self.nb, i, self.re_nd, self.cone_h, M_ALL)
                        if lam >= operators.CONE_EIGEN_MIN and empty == 0:
                            surf = 0
                act = 1 - surf
            self.surface[i] = surf
            self.active[i] = act
            if ti.static(self.surface_head):
                ps = 0.0
                if k == FLUID and surf == 1:
                    if ti.static(not self.cone):   # else the scan cone's normal, computed above
                        nrm = operators.surface_normal(self.nb, i, self.re_nd, M_ALL)
                    ps = self.rho * ti.max(0.0, -self.gravity.dot(nrm)) * self.half_l0
                    if ti.static(self.extrapolate):
                        if ps > 0.0:   # a value of 0 (vertical face, overhang) stays 0: no gradient pass
                            # p holds the last step's solution here (the warm start)
                            g, _M = operators.pressure_gradient_about(
                                self.nb, i, self.state.p, self.state.p[i], self.re_grad, self.n0_grad, M_SOLVE,
                                ti.static(self.force_corrected), self.guard, self.force_support)
                            ps = ti.min(ps, ti.max(0.0, -g.dot(nrm)) * self.half_l0)
                self.p_surface[i] = ps
        if ti.static(self.store_weights):
            # each row's unknown neighbours within re_lap, then their offsets in the store
            ti.loop_config(serialize=self.serial_small)
            for i in range(self.capacity):
                m = 0
                if self.active[i]:
                    acc = ti.Struct(m=0)
                    self.nb.for_each_neighbour(i, self.state.x[i], self.re_lap, M_SOLVE,
                                               ti.static(self._count_body()), acc)
                    m = acc.m
                self.n_pair[i] = m
            exclusive_scan(self.n_pair, self.pstart, self.block_sum, self.capacity, self.serial_cheap)
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            dg = 0.0
            touch = 0
            if self.active[i]:
                acc = ti.Struct(s=0.0, touch=0, ds=0.0, k=0, fits=0)
                if ti.static(self.store_weights):
                    acc.k = self.pstart[i]
                    acc.fits = self.pstart[self.capacity] <= self.max_pairs
                self.nb.for_each_neighbour(i, self.state.x[i], self.re_lap, M_SOLVE,
                                           ti.static(self._diag_body(store=self.store_weights)), acc)
                dg = self.lap_coef * acc.s + self.compressibility * self.rho / (dt * dt)
                touch = acc.touch
                if ti.static(self.surface_head):
                    self.rhs_surface[i] = self.lap_coef * acc.ds
                if dg <= 0.0:
                    # No fluid or wall neighbour at all: nothing to solve, p = 0.  Such a
                    # row is nobody's neighbour, so the other rows' reads of active[] in
                    # this loop do not depend on it.
                    self.active[i] = 0
                    self.surface[i] = 1
            self.diag[i] = dg
            # the seed of anchor(): rows touching a Dirichlet row reach one
            self.label[i] = touch
        need = 0
        if ti.static(self.store_weights):
            need = self.pstart[self.capacity]
        return need

    # ---- the entries, for preconditioners (with stored pair weights) ---------------------
    # Row i's off-diagonal entries are k in pair_entries(i): column entry_col(k) and
    # A_ij = -entry_coupling(k).  Preconditioners read the operator through these alone.
    @ti.func
    def pair_entries(self, i):
        """(first, end) of row i's matvec entries."""
        return self.pstart[i], self.pstart[i + 1]

    @ti.func
    def entry_col(self, k):
        """The column j of entry k."""
        return self.pcol[k]

    @ti.func
    def entry_coupling(self, k):
        """-A_ij of entry k: c w_ij (the Laplacian coefficient times the pair weight)."""
        return self.lap_coef * self.w_pair[k]

    def _diag_body(self, store=False):
        # with ``store``: the unknown neighbours' columns and weights go to the pair store in
        # visiting order, when it has room for every row's (acc.fits)
        re = self.re_lap

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            w = weight(r, re)
            acc.s += w
            if self.active[j] == 0:
                acc.touch = 1
                if ti.static(self.surface_head):
                    acc.ds += w * self.p_surface[j]
            elif ti.static(store):
                if acc.fits:
                    self.pcol[acc.k] = j
                    self.w_pair[acc.k] = w
                acc.k += 1
        return body

    def _count_body(self):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if self.active[j]:
                acc.m += 1
        return body

    # ---- clusters without a Dirichlet row ------------------------------------------------
    @ti.func
    def _for_each_unknown(self, i, body: ti.template(), acc: ti.template()):
        # the neighbours within re_lap that are unknowns (the bodies test active[j]): with
        # stored weights the store holds exactly those, without distances to test
        if ti.static(self.store_weights):
            k0, k1 = self.pair_entries(i)
            for k in range(k0, k1):
                body(i, self.pcol[k], ti.Vector.zero(float, self.dim), 0.0, acc)
        else:
            self.nb.for_each_neighbour(i, self.state.x[i], self.re_lap, M_SOLVE, body, acc)

    @ti.func
    def _reach_sweep(self, reverse: ti.template()):
        # In-place sweeps in cell order: reach travels far within one sweep; the fixed
        # point (every row connected to a Dirichlet row) does not depend on the order.
        self.changed[None] = 0
        n = self.grid.cell_start[self.grid.ncell_total[None]]
        ti.loop_config(serialize=self.serial_small)
        for s in range(n):
            i = self.grid.sorted_ids[n - 1 - s if reverse else s]
            if self.active[i] and self.label[i] == 0:
                acc = ti.Struct(s=0)
                self._for_each_unknown(i, ti.static(self._reach_body()), acc)
                if acc.s > 0:
                    self.label[i] = 1
                    self.changed[None] = 1

    @ti.kernel
    def _reach_batch(self) -> ti.i32:
        """REACH_SWEEPS sweeps, alternating direction, in one launch; then -1 if the last
        one still changed a label (another batch is needed), else the number of rows no
        Dirichlet row reaches, each labelled -(i+1) for the label sweeps."""
        for k in ti.static(range(REACH_SWEEPS)):
            self._reach_sweep(k % 2)
        count = -1
        if self.changed[None] == 0:
            count = 0
            # Unreached rows start at -(i+1); min-label propagation leaves every row of an
            # unanchored cluster at -(largest id in it + 1): a unique representative.
            ti.loop_config(serialize=self.serial_small)
            for i in range(self.capacity):
                if self.active[i] and self.label[i] == 0:
                    self.label[i] = -(i + 1)
                    count += 1
        return count

    def _reach_body(self):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if self.active[j] and self.label[j] == 1:
                acc.s = 1
        return body

    @ti.kernel
    def _spread_labels(self, reverse: ti.i32):
        self.changed[None] = 0
        n = self.grid.cell_start[self.grid.ncell_total[None]]
        ti.loop_config(serialize=self.serial_small)
        for s in range(n):
            i = self.grid.sorted_ids[n - 1 - s if reverse else s]
            if self.active[i] and self.label[i] < 0:
                acc = ti.Struct(s=self.label[i])
                self._for_each_unknown(i, ti.static(self._label_body()), acc)
                if acc.s < self.label[i]:
                    self.label[i] = acc.s
                    self.changed[None] = 1

    def _label_body(self):
        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if self.active[j] and self.label[j] < 0:
                acc.s = ti.min(acc.s, self.label[j])
        return body

    @ti.kernel
    def _pin(self) -> ti.i32:
        pinned = 0
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            if self.active[i] and self.label[i] == -(i + 1):
                # the cluster's representative becomes a Dirichlet row; its neighbours
                # keep it on their diagonal, as for any Dirichlet neighbour
                self.active[i] = 0
                self.surface[i] = 1
                pinned += 1
        return pinned

    def _sweep(self, kernel):
        reverse = 0
        for _ in range(4 * self.capacity + 4):
            kernel(reverse)
            if not self.changed[None]:
                return
            reverse ^= 1

    def anchor(self) -> int:
        """Pin one row of every cluster of unknowns that touches no Dirichlet row.

        Returns the number of rows pinned (0 in every ordinary free-surface flow).
        :meth:`mark_rows` has seeded ``label`` (1: touches a Dirichlet row).
        """
        for _ in range(4 * self.capacity + 4):
            unreached = self._reach_batch()
            if unreached >= 0:
                break
        if unreached == 0:
            return 0
        self._sweep(self._spread_labels)
        return self._pin()

    # ---- source term ---------------------------------------------------------------------
    @ti.kernel
    def source(self, dt: float, mode: ti.template(), corrected: ti.template(), gamma: float):
        """rhs_i = -b_i for active rows (A p = -lap p).  See the module docstring for b."""
        ti.loop_config(serialize=self.serial_small)
        for i in range(self.capacity):
            b = 0.0
            if self.active[i]:
                if ti.static(mode in ("hs", "ecs")):
                    rate = operators.number_density_rate(self.nb, i, self.state.v, self.re_nd, M_ALL)
                    b -= self.rho / (self.n0_nd * dt) * rate
                    if ti.static(mode == "ecs"):
                        err = (self.state.n[i] - self.n0_nd) / self.n0_nd
                        b -= ti.abs(err) * self.rho / (self.n0_nd * dt) * rate
                        b -= ti.abs(dt * rate / self.n0_nd) * self.rho / (dt * dt) * err
                else:
                    if ti.static(mode != "pnd"):
                        div = operators.divergence(self.nb, i, self.state.v, self.re_grad, self.n0_grad,
                                                   M_SOLVE, corrected, self.guard)
                        b += self.rho / dt * div
                    if ti.static(mode != "divergence"):
                        if ti.static(self.smooth_pnd):
                            ns = operators.smooth_density(self.nb, i, self.re_lap, M_ALL)
                            b -= gamma * self.rho / (dt * dt) * (ns - self.n0_smooth) / self.n0_smooth
                        else:
                            b -= gamma * self.rho / (dt * dt) * (self.state.n[i] - self.n0_nd) / self.n0_nd
            if ti.static(self.surface_head):
                if self.active[i]:
                    b -= self.rhs_surface[i]
            self.rhs[i] = -b

    @ti.kernel
    def set_dirichlet(self, p: ti.template()):
        """p_i = the Dirichlet value on the free-surface rows (the solve holds them at 0)."""
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if ti.static(self.surface_head):
                if self.surface[i] and self.state.kind[i] == FLUID:
                    p[i] = self.p_surface[i]

    # ---- the operator --------------------------------------------------------------------
    @ti.func
    def apply(self, x: ti.template(), i):
        """(A x)_i: diagonal times x_i minus the unknown neighbours' weighted values."""
        s = 0.0
        if ti.static(self.store_weights):
            k0, k1 = self.pair_entries(i)
            for k in range(k0, k1):
                s += self.w_pair[k] * x[self.pcol[k]]
        else:
            acc = ti.Struct(s=0.0)
            self.nb.for_each_neighbour(i, self.state.x[i], self.re_lap, M_SOLVE,
                                       ti.static(self._offdiag_body(x)), acc)
            s = acc.s
        return self.diag[i] * x[i] - self.lap_coef * s

    def _offdiag_body(self, x):
        re = self.re_lap

        @ti.func
        def body(i, j, rij, r, acc: ti.template()):
            if self.active[j]:
                acc.s += weight(r, re) * x[j]
        return body
