"""Inline inverse of the symmetric d x d moment matrix (d = 2, 3) with a scale-free guard.

The corrected gradient (Iribe & Nakaza eq. (17)) needs ``C_i^{-1}`` per particle.  It is
computed in closed form (2x2) or by adjugate/determinant (3x3).  Where ``C_i`` is singular
or ill-conditioned (too few neighbours, or neighbours on a line or plane) the inverse is
meaningless; the guard compares ``det C`` with ``(tr C / d)^d`` -- the determinant of the
isotropic matrix with the same trace -- so it does not depend on l0 or on the units.
"""

import taichi as ti


@ti.func
def det_ratio(C: ti.template()):
    """det(C) / (tr(C)/d)^d: 1 for an isotropic neighbourhood, 0 for a degenerate one."""
    d = ti.static(C.n)
    tr = 0.0
    for k in ti.static(range(d)):
        tr += C[k, k]
    ratio = 0.0
    if tr > 0.0:
        ratio = C.determinant() / (tr / d) ** d
    return ratio


@ti.func
def inverse_guarded(C: ti.template(), guard, fallback):
    """(C^{-1}, True) if det_ratio(C) > guard, else (fallback * I, False).

    ``fallback * I`` with ``fallback = d`` makes the corrected gradient fall back to the
    standard one, since on an isotropic lattice C = I/d (Iribe & Nakaza eq. (18)).
    """
    d = ti.static(C.n)
    inv = ti.Matrix.identity(float, d) * fallback
    ok = False
    if det_ratio(C) > guard:
        ok = True
        det = C.determinant()
        if ti.static(d == 2):
            inv = ti.Matrix([[C[1, 1], -C[0, 1]], [-C[1, 0], C[0, 0]]]) / det
        else:
            inv = ti.Matrix([
                [C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1], C[0, 2] * C[2, 1] - C[0, 1] * C[2, 2],
                 C[0, 1] * C[1, 2] - C[0, 2] * C[1, 1]],
                [C[1, 2] * C[2, 0] - C[1, 0] * C[2, 2], C[0, 0] * C[2, 2] - C[0, 2] * C[2, 0],
                 C[0, 2] * C[1, 0] - C[0, 0] * C[1, 2]],
                [C[1, 0] * C[2, 1] - C[1, 1] * C[2, 0], C[0, 1] * C[2, 0] - C[0, 0] * C[2, 1],
                 C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]],
            ]) / det
    return inv, ok
