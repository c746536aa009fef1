"""SSOR preconditioner (serial forward and backward sweeps over the stored entries).

    M = (D/w + L) (D/w)^-1 (D/w + U)

(Saad, Iterative Methods for Sparse Linear Systems, 2nd ed., §10.2; the constant factor
w(2-w) is left out: CG is invariant to it).  With ``A = D - C`` and ``C_ij`` the operator's
``entry_coupling``, ``L_ij = -C_ij`` for ``j < i``: a forward sweep ``(D/w + L) y = r``, then
a backward one ``(D/w + U) z = (D/w) y``, each serial in row order.  For the CPU.
"""
import taichi as ti

from .jacobi import Jacobi


@ti.data_oriented
class SSOR(Jacobi):
    name = "ssor"
    refines = True
    needs_entries = True

    def __init__(self, capacity: int, omega: float = 1.7):
        if not 0.0 < omega < 2.0:
            raise ValueError(f"omega = {omega!r}: SSOR needs 0 < omega < 2")
        self.capacity = int(capacity)
        self.omega = float(omega)

    @ti.func
    def apply(self, op: ti.template(), r: ti.template(), z: ti.template()):
        """z = M^-1 r (replaces the Jacobi z the PCG computed)."""
        w = ti.static(self.omega)
        ti.loop_config(serialize=True)
        for i in range(self.capacity):
            yi = 0.0
            if op.active[i]:
                s = r[i]
                k0, k1 = op.pair_entries(i)
                for k in range(k0, k1):
                    j = op.entry_col(k)
                    if j < i:
                        s += op.entry_coupling(k) * z[j]
                yi = s * w / op.diag[i]
            z[i] = yi
        ti.loop_config(serialize=True)
        for s_ in range(self.capacity):
            i = self.capacity - 1 - s_
            if op.active[i]:
                s = 0.0
                k0, k1 = op.pair_entries(i)
                for k in range(k0, k1):
                    j = op.entry_col(k)
                    if j > i:
                        s += op.entry_coupling(k) * z[j]
                z[i] += s * w / op.diag[i]
