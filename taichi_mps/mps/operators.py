"""MPS differential operators as ``ti.func``s over the neighbour grid, one per equation.

Notation: ``r_ij = r_j - r_i``, ``w_ij = w(|r_ij|)`` (see :mod:`weights`), ``d`` the dimension,
``n0`` the lattice number density of the radius used.  Every function takes the grid ``nb``
(which knows positions and kinds), the particle ``i``, the radius and the neighbour
``mask`` (kind bits, compile-time), so each caller states exactly which particles take part.
Equation numbers are those of Iribe & Nakaza (the seed paper).
"""

import taichi as ti

from .smallmat import inverse_guarded, sym_eigen_min
from .weights import weight, wendland

SQRT2 = 2.0 ** 0.5
# below this smallest eigenvalue a neighbourhood is too sparse for a normal: free surface
# without the cone test (Marrone et al. 2010, section 3.2: lambda <= 0.2)
CONE_EIGEN_MIN = 0.2
# the cone's smoothing length h in l0 (Marrone et al. 2010 use h = 4/3 dx; searched to 2h)
CONE_H_RATIO = 4.0 / 3.0
# the normal's C^{-1}: scale-free guard of smallmat, falling back to the identity (the
# uncorrected direction) only for a degenerate neighbourhood
CONE_NORMAL_GUARD = 1e-3


# ---- neighbour-sum bodies (closures over the field and the radius) ----------------------
def _nd_body(re, w=weight):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.s += w(r, re)
    return body


def _grad_body(phi, re, corrected):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        wr = weight(r, re) / (r * r)
        acc.g += (phi[j] - phi[i]) * wr * rij
        if ti.static(corrected):
            acc.C += wr * rij.outer_product(rij)
    return body


def _lap_body(phi, re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.s += (phi[j] - phi[i]) * weight(r, re)
    return body


def _div_body(u, re, corrected):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        wr = weight(r, re) / (r * r)
        du = u[j] - u[i]
        if ti.static(corrected):
            acc.S += wr * rij.outer_product(du)
            acc.C += wr * rij.outer_product(rij)
        else:
            acc.s += wr * du.dot(rij)
    return body


def _moment_body(re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.C += weight(r, re) / (r * r) * rij.outer_product(rij)
    return body


def _pgrad_adj_body(p, minv, re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.g += (weight(r, re) / (r * r)) * ((p[i] * minv[i] + p[j] * minv[j]) @ rij)
    return body


def _moment_nd_body(re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        w = weight(r, re)
        acc.C += w / (r * r) * rij.outer_product(rij)
        acc.s += w
    return body


def _normal_body(re):
    moment = _moment_nd_body(re)

    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        moment(i, j, rij, r, acc)
        acc.g += weight(r, re) / (r * r) * rij
    return body


def _cone_body(h):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        along = rij.dot(acc.n)
        if r < SQRT2 * h:
            # near: the cone's apex region, a square of half-diagonal h about x_i + h n
            if (rij - along * acc.n).norm() + ti.abs(along - h) < h:
                acc.hit = 1
        elif (rij - h * acc.n).norm() < h:
            acc.hit = 1
    return body


def _nd_rate_body(u, re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.s -= re * rij.dot(u[j] - u[i]) / (r * r * r)
    return body


def _min_body(phi):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        acc.s = ti.min(acc.s, phi[j])
    return body


def _pgrad_body(p, p_hat, re, corrected):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        wr = weight(r, re) / (r * r)
        acc.g += (p[j] - p_hat) * wr * rij
        if ti.static(corrected):
            acc.C += wr * rij.outer_product(rij)
    return body


def _pgrad_sym_body(p, p_hat, re):
    @ti.func
    def body(i, j, rij, r, acc: ti.template()):
        wr = weight(r, re) / (r * r)
        acc.g += ((p[i] + p[j]) - (p_hat[i] + p_hat[j])) * wr * rij
    return body


# ---- operators ---------------------------------------------------------------------------
@ti.func
def number_density(nb: ti.template(), i, re, mask: ti.template()):
    """n_i = sum_{j != i} w_ij  (eq. (4))."""
    acc = ti.Struct(s=0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_nd_body(re)), acc)
    return acc.s


@ti.func
def smooth_density(nb: ti.template(), i, re, mask: ti.template()):
    """sum_{j != i} W(|r_ij|), W Wendland's C2 weight (:func:`~.weights.wendland`)."""
    acc = ti.Struct(s=0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_nd_body(re, wendland)), acc)
    return acc.s


@ti.func
def number_density_rate(nb: ti.template(), i, u: ti.template(), re, mask: ti.template()):
    """Dn_i/Dt = sum_j dw/dr d|r_ij|/dt = -sum_j re (r_ij . u_ij) / |r_ij|^3 for w = re/r - 1
    (u_ij = u_j - u_i): the exact rate of change of n_i (eq. (4)) under the velocities u, the
    HS source's divergence (Khayyer & Gotoh 2009, Coastal Eng. 56, eq. 19)."""
    acc = ti.Struct(s=0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_nd_rate_body(u, re)), acc)
    return acc.s


@ti.func
def _shape_eigen_min(C: ti.template(), s):
    """Smallest eigenvalue of d C / s (C = sum w r (x) r / |r|^2, s = sum w); 0 when s = 0."""
    out = 0.0
    if s > 0.0:
        out = sym_eigen_min(C * (ti.static(C.n) / s))
    return out


@ti.func
def scan_cone(nb: ti.template(), i, re, h, mask: ti.template()):
    """(lambda_i, empty_i, n_i): the free-surface test of Marrone et al. (2010, Comput. Methods
    Appl. Mech. Engrg. 199, section 3.2) on the MPS moment matrix.

    lambda_i is the smallest eigenvalue of d C_i / n_i (1 on an isotropic neighbourhood, about
    0.74 on the flat surface of a 2D lattice at re = 2.1 l0, 0 without neighbours); the normal
    is the corrected gradient of a constant's truncation, pointing away from the neighbours,

        nu_i = -C_i^{-1} sum_j w_ij r_ij / |r_ij|^2,     n_i = nu_i / |nu_i|,

    and with T = x_i + h n_i (h the smoothing length: the cone is searched to 2h, the SPH
    kernel's support; Marrone et al. take h = 4/3 dx, :data:`CONE_H_RATIO`), neighbour j lies
    in the scan cone when

        |r_ij| <  sqrt(2) h:  |r_ij - (r_ij . n_i) n_i| + |r_ij . n_i - h| < h
        |r_ij| >= sqrt(2) h:  |x_j - T| < h.

    ``empty_i`` is 1 when no neighbour (of ``mask``) lies in the cone: particle i faces empty
    space along n_i.  A flat lattice surface's top layer is empty (its nearest neighbours sit
    at r . n <= 0), the layer below is not (the particle above it is l0/3 from T along n),
    nor is a particle beside a one-particle vacancy (the particle beyond it, face-on, lies
    2 l0/3 from T; diagonally, (2, 1) l0 away lies 1.06 l0 from T).  Without neighbours
    (nu_i = 0) empty_i = 1.  The normal and lambda_i come from the neighbours within ``re``,
    the cone from those within 2h; n_i is returned too (zero where nu_i = 0)."""
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d), C=ti.Matrix.zero(float, d, d), s=0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_normal_body(re)), acc)
    lam = _shape_eigen_min(acc.C, acc.s)
    empty = 1
    n = _normal_of(acc)
    if n.norm() > 0.0:
        cone = ti.Struct(n=n, hit=0)
        nb.for_each_neighbour(i, nb.state.x[i], 2.0 * h, mask, ti.static(_cone_body(h)), cone)
        empty = 1 - cone.hit
    return lam, empty, n


@ti.func
def _normal_of(acc: ti.template()):
    """-C^{-1} g / |C^{-1} g| from a :func:`_normal_body` sum; zero without neighbours."""
    out = ti.Vector.zero(float, ti.static(acc.g.n))
    if acc.s > 0.0:
        inv, _ok = inverse_guarded(acc.C, CONE_NORMAL_GUARD, 1.0)
        nu = -(inv @ acc.g)
        nn = nu.norm()
        if nn > 0.0:
            out = nu / nn
    return out


@ti.func
def surface_normal(nb: ti.template(), i, re, mask: ti.template()):
    """The outward unit normal of :func:`scan_cone`, nu_i = -C_i^{-1} sum_j w_ij r_ij / |r_ij|^2
    normalised (zero without neighbours)."""
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d), C=ti.Matrix.zero(float, d, d), s=0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_normal_body(re)), acc)
    return _normal_of(acc)


@ti.func
def moment_matrix_inverse(C: ti.template(), n0, guard):
    """C_i^{-1} for the normalised moment matrix C_i = (1/n0) sum w_ij r_ij (x) r_ij / |r_ij|^2.

    Falls back to d*I (the standard gradient, eq. (18)) where the guard rejects C_i.
    """
    return inverse_guarded(C / n0, guard, ti.static(C.n) * 1.0)


@ti.func
def gradient(nb: ti.template(), i, phi: ti.template(), re, n0, mask: ti.template(),
             corrected: ti.template(), guard):
    """Gradient of the scalar field ``phi`` at particle i.

    Standard (eq. (1)):   <grad phi>_i = d/n0 sum (phi_j - phi_i) r_ij / |r_ij|^2 w_ij
    Corrected (eq. (17)): <grad phi>_i = C_i^{-1} (1/n0) sum w_ij (phi_j - phi_i) r_ij / |r_ij|^2
    The corrected form is exact for linear phi wherever the neighbours span d dimensions.
    """
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d), C=ti.Matrix.zero(float, d, d))
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_grad_body(phi, re, corrected)), acc)
    out = acc.g * (d / n0)
    if ti.static(corrected):
        inv, ok = moment_matrix_inverse(acc.C, n0, guard)
        out = inv @ acc.g / n0
    return out


@ti.func
def laplacian(nb: ti.template(), i, phi: ti.template(), re, n0, lam, mask: ti.template()):
    """<lap phi>_i = 2d/(lambda n0) sum (phi_j - phi_i) w_ij  (eq. (2)); phi scalar or vector."""
    acc = ti.Struct(s=phi[i] * 0.0)
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_lap_body(phi, re)), acc)
    return acc.s * (2.0 * nb.dim / (lam * n0))


@ti.func
def divergence(nb: ti.template(), i, u: ti.template(), re, n0, mask: ti.template(),
               corrected: ti.template(), guard):
    """Velocity divergence (eq. (22)) as the trace of the velocity-gradient tensor.

    Standard: d/n0 sum (u_j - u_i) . r_ij / |r_ij|^2 w_ij.
    Corrected: tr(C_i^{-1} S_i), S_i = (1/n0) sum w_ij r_ij (x) (u_j - u_i) / |r_ij|^2, i.e. the
    sum of the corrected (eq. (17)) derivatives of each velocity component along its axis.
    """
    d = ti.static(nb.dim)
    acc = ti.Struct(s=0.0, S=ti.Matrix.zero(float, d, d), C=ti.Matrix.zero(float, d, d))
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_div_body(u, re, corrected)), acc)
    out = acc.s * (d / n0)
    if ti.static(corrected):
        inv, ok = moment_matrix_inverse(acc.C, n0, guard)
        out = (inv @ acc.S).trace() / n0
    return out


@ti.func
def neighbourhood_min(nb: ti.template(), i, phi: ti.template(), re, mask: ti.template()):
    """min(phi_i, min_j phi_j) over the neighbourhood: p-hat_i of the pressure gradient."""
    acc = ti.Struct(s=phi[i])
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_min_body(phi)), acc)
    return acc.s


@ti.func
def force_matrix_of(C: ti.template(), n0, corrected: ti.template(), guard, support=0.0):
    """M_i of the pressure force from i's moment sum C_i (see :func:`pressure_gradient`):
    C_i^{-1} n0 where the guard admits it (corrected) and the neighbourhood's weakest direction
    carries at least ``support`` of a full lattice's moment, lambda_min(d C_i / n0) >= support
    (a flat surface's half neighbourhood: 0.5; a spray particle's few neighbours: little),
    else d I."""
    d = ti.static(C.n)
    M = ti.Matrix.identity(float, d) * d
    if ti.static(corrected):
        inv, _good = moment_matrix_inverse(C, n0, guard)
        M = inv
        if support > 0.0:
            if sym_eigen_min(C / n0) * d < support:
                M = ti.Matrix.identity(float, d) * d
    return M


@ti.func
def pressure_gradient(nb: ti.template(), i, p: ti.template(), re, n0, mask: ti.template(),
                      corrected: ti.template(), guard, support=0.0):
    """Pressure gradient with the minimum-pressure stabilisation (Koshizuka & Oka 1996).

    Eq. (1) or (17) applied to the differences ``p_j - p-hat_i`` where p-hat_i is the minimum
    pressure over i's neighbourhood: in the standard form every pair term is repulsive,

        <grad p>_i = M_i (1/n0) sum_j (p_j - p-hat_i) r_ij w_ij / |r_ij|^2,

    M_i = C_i^{-1} (corrected, where the guard and ``support`` admit C_i, :func:`force_matrix_of`)
    or d I (standard).  A flat free
    surface's top particle (p = 0) sees half its neighbourhood, so the standard form gives it
    half the pressure gradient below it and the column below rises by about rho g l0 / 2.
    """
    g, _M = pressure_gradient_terms(nb, i, p, re, n0, mask, corrected, guard, support)
    return g


@ti.func
def pressure_gradient_terms(nb: ti.template(), i, p: ti.template(), re, n0, mask: ti.template(),
                            corrected: ti.template(), guard, support=0.0):
    """(<grad p>_i, M_i) of :func:`pressure_gradient`."""
    return pressure_gradient_about(nb, i, p, neighbourhood_min(nb, i, p, re, mask), re, n0, mask, corrected,
                                   guard, support)


@ti.func
def pressure_gradient_about(nb: ti.template(), i, p: ti.template(), p_hat, re, n0, mask: ti.template(),
                            corrected: ti.template(), guard, support=0.0):
    """(M_i (1/n0) sum_j (p_j - p_hat) r_ij w_ij / |r_ij|^2, M_i): :func:`pressure_gradient` about a
    given reference p_hat (p_hat = p_i: the plain corrected gradient of p, exact for linear p)."""
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d), C=ti.Matrix.zero(float, d, d))
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_pgrad_body(p, p_hat, re, corrected)), acc)
    M = force_matrix_of(acc.C, n0, corrected, guard, support)
    return M @ acc.g / n0, M


@ti.func
def pressure_pair_term(M_i: ti.template(), p_i, p_j, rij, r, re, n0):
    """The pair part of :func:`pressure_gradient`: with S_i = (1/n0) sum_j M_i r_ij w_ij / |r_ij|^2,

        <grad p>_i = sum_j T_ij - N_i,   T_ij = (p_i + p_j) M_i r_ij w_ij / (n0 |r_ij|^2),   N_i = (p_i + p-hat_i) S_i;

    S_i vanishes where i's neighbourhood is complete, and with M = d I (the standard form)
    T_ij = -T_ji: the antisymmetric CMPS pair force (Khayyer & Gotoh 2008, Coastal Eng. 55)."""
    return (p_i + p_j) * (weight(r, re) / (n0 * r * r)) * (M_i @ rij)


@ti.func
def divergence_matrix(nb: ti.template(), i, re, n0, mask: ti.template(), corrected: ti.template(), guard):
    """M_i of the divergence as :func:`divergence` takes it: (div u)_i = sum_j a_ij . (u_j - u_i),
    a_ij = M_i r_ij w_ij / (n0 |r_ij|^2), with M_i = C_i^{-1} (corrected, guarded) or d I: the
    pressure force's M_i."""
    return force_matrix(nb, i, re, n0, mask, corrected, guard)


@ti.func
def force_matrix(nb: ti.template(), i, re, n0, mask: ti.template(), corrected: ti.template(), guard):
    """M_i of the pressure force (:func:`pressure_gradient`, :func:`force_matrix_of`), from a
    pass over i's neighbours of ``mask``."""
    d = ti.static(nb.dim)
    acc = ti.Struct(C=ti.Matrix.zero(float, d, d))
    if ti.static(corrected):
        nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_moment_body(re)), acc)
    return force_matrix_of(acc.C, n0, corrected, guard)


@ti.func
def pressure_gradient_adjoint(nb: ti.template(), i, p: ti.template(), minv: ti.template(), re, n0,
                              mask: ti.template()):
    """The pressure gradient that is minus the adjoint of the PPE source's divergence
    (:func:`divergence`, standard or corrected, eq. (22) with eq. (1) or (17)):

        <grad p>_i = 1/n0 sum_j (p_i M_i + p_j M_j) r_ij w_ij / |r_ij|^2,

    so that sum_i u_i . <grad p>_i = -sum_j p_j <div u>_j for any velocities: the pressure
    work equals the work the divergence source asks for, and with the divergence source the
    projection u = u* - dt/rho grad p cannot add kinetic energy while the MPS Laplacian is at
    least half as stiff as div(grad) (it is about three times as stiff on a particle-scale
    pressure spike, equal on smooth fields).  The pair term is symmetric in i and j times
    r_ij: pressure forces between fluid particles are equal and opposite (momentum is
    conserved); with standard M = d I it is the CMPS force (Khayyer & Gotoh 2008) without p-hat.
    ``minv`` holds M of every particle that carries pressure (:func:`divergence_matrix`)."""
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d))
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_pgrad_adj_body(p, minv, re)), acc)
    return acc.g / n0


@ti.func
def pressure_gradient_symmetric(nb: ti.template(), i, p: ti.template(), p_hat: ti.template(), re, n0,
                                mask: ti.template()):
    """Antisymmetric pressure gradient of CMPS (Khayyer & Gotoh 2008, Coastal Eng. 55, eq. 13):

        <grad p>_i = d/n0 sum_j [(p_i + p_j) - (p-hat_i + p-hat_j)] r_ij w_ij / |r_ij|^2

    with p-hat the neighbourhood minimum of each particle (``p_hat``, computed beforehand).
    The pair term is symmetric in i and j times r_ij, so the pressure forces of two fluid
    particles are equal and opposite: linear momentum is conserved to round-off."""
    d = ti.static(nb.dim)
    acc = ti.Struct(g=ti.Vector.zero(float, d))
    nb.for_each_neighbour(i, nb.state.x[i], re, mask, ti.static(_pgrad_sym_body(p, p_hat, re)), acc)
    return acc.g * (d / n0)
