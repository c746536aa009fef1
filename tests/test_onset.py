"""The released column (onset of a dam break) against its t = 0+ potential-flow solution.

The reference series (taichi_mps.validate.onset.potential_flow) is checked first against an
independent direct solve (a finite-difference Laplace problem in numpy); then the solver's
pressure and acceleration after the first steps against the series, with the package default
method, over dim and precision; classical MPS (pnd source) is the contrast that the same
bounds reject: its pressure is a compressibility response that has not caught up after the
first steps (README: Validation).
"""
import numpy as np
import pytest

from taichi_mps.validate import onset

H, L = 0.2, 0.4
RHO_G = onset.RHO * onset.G


def laplace_fd(nx, ny):
    """p on the cell centres of [0, L] x [0, H] (xi from the gate), by the 5-point Laplacian:
    p = 0 on the gate and the surface (ghost = -inside), dp/dy = -rho g on the floor and
    dp/dxi = 0 on the back wall (ghosts by the flux); one dense solve."""
    hx, hy = L / nx, H / ny
    n = nx * ny
    a = np.zeros((n, n))
    b = np.zeros(n)

    def idx(i, j):
        return i * ny + j

    for i in range(nx):
        for j in range(ny):
            r = idx(i, j)
            for di, dj, h in ((-1, 0, hx), (1, 0, hx), (0, -1, hy), (0, 1, hy)):
                ii, jj = i + di, j + dj
                w = 1.0 / h ** 2
                a[r, r] -= w
                if 0 <= ii < nx and 0 <= jj < ny:
                    a[r, idx(ii, jj)] += w
                elif ii < 0 or jj >= ny:      # gate, surface: p = 0 on the face
                    a[r, r] -= w
                elif ii >= nx:                # back wall: no flux
                    a[r, r] += w
                else:                         # floor: p_ghost = p + rho g hy
                    a[r, r] += w
                    b[r] -= w * RHO_G * hy
    p = np.linalg.solve(a, b).reshape(nx, ny)
    xi = (np.arange(nx) + 0.5) * hx
    y = (np.arange(ny) + 0.5) * hy
    gx, gy = np.meshgrid(xi, y, indexing="ij")
    return gx, gy, p


def test_series_matches_a_direct_laplace_solve():
    """The series and a second-order finite-difference solve agree: RMS under 1e-4 of
    rho g H, 1e-3 at most away from the gate's foot (the released corner, where the
    solution's gradient is singular and the grid converges at first order), and the
    difference shrinks at second order as the grid is halved: the series solves the
    boundary-value problem the docstring states."""
    rms, far = [], []
    for nx in (40, 80):
        xi, y, p = laplace_fd(nx, nx // 2)
        d = np.abs(p - onset.potential_flow(xi, y, H, L)[0]) / (RHO_G * H)
        rms.append(np.sqrt((d ** 2).mean()))
        far.append(d[np.hypot(xi, y) > 0.1 * H].max())
    assert rms[1] < 1e-4 and far[1] < 1e-3, (rms, far)
    assert rms[0] / rms[1] > 3.0 and far[0] / far[1] > 3.0, (rms, far)


def test_series_boundary_conditions_and_acceleration():
    """p = 0 on the free faces, no flow through the floor and the back wall (a_y = 0 at
    y = 0, a_xi = 0 at xi = L), and the acceleration is minus the pressure's gradient
    over rho plus gravity (central differences of the series' own p)."""
    s = np.linspace(0.01, 0.99, 25)
    assert np.abs(onset.potential_flow(s * L, np.full_like(s, H), H, L)[0]).max() < 1e-9 * RHO_G * H
    assert np.abs(onset.potential_flow(np.zeros_like(s), s * H, H, L)[0]).max() < 2e-3 * RHO_G * H
    assert np.abs(onset.potential_flow(s * L, np.zeros_like(s), H, L)[2]).max() < 1e-9
    assert np.abs(onset.potential_flow(np.full_like(s, L), s * H, H, L)[1]).max() < 1e-9
    xi, y = np.meshgrid(np.linspace(0.1, 0.9, 9) * L, np.linspace(0.1, 0.9, 9) * H, indexing="ij")
    e = 1e-5
    _, a_xi, a_y = onset.potential_flow(xi, y, H, L)
    dp_dxi = (onset.potential_flow(xi + e, y, H, L)[0] - onset.potential_flow(xi - e, y, H, L)[0]) / (2 * e)
    dp_dy = (onset.potential_flow(xi, y + e, H, L)[0] - onset.potential_flow(xi, y - e, H, L)[0]) / (2 * e)
    np.testing.assert_allclose(a_xi, -dp_dxi / onset.RHO, atol=1e-4 * onset.G)
    np.testing.assert_allclose(a_y, -dp_dy / onset.RHO - onset.G, atol=1e-4 * onset.G)
    # the released corner falls and spreads: the surface near the gate accelerates down and out
    _, a_xi, a_y = onset.potential_flow(np.array([0.05 * H]), np.array([0.95 * H]), H, L)
    assert a_y[0] < -0.3 * onset.G and a_xi[0] < 0


# (dim, H / l0): interior pressure RMS, floor pressure mean, interior and top-layer
# acceleration RMS bounds (measured: 2D 0.0027 / -0.005 / 0.017 / 0.013, 3D 0.014 / +0.005 /
# 0.035 / 0.021; `validate onset`)
BOUNDS = {(2, 20): (0.006, 0.015, 0.035, 0.03), (3, 10): (0.025, 0.015, 0.06, 0.04)}


@pytest.mark.parametrize("dim,n", sorted(BOUNDS))
def test_released_column_matches_potential_flow(dim, n, precision):
    """After 10 steps (0.07 sqrt(H/g)) the default method's pressure and acceleration are the
    t = 0+ potential flow's, in 2D and 3D, f64 and f32, on the floor too."""
    m = onset.measure(dim, H / n)
    p_rms, floor, a_rms, top = BOUNDS[(dim, n)]
    assert m["p_rms"] < p_rms, m["p_rms"]
    assert abs(m["floor_mean"]) < floor, m["floor_mean"]
    assert m["a_rms"] < a_rms, m["a_rms"]
    assert m["top_rms"] < top, m["top_rms"]


@pytest.mark.parametrize("dim,n", sorted(BOUNDS))
def test_classical_mps_is_rejected_by_the_same_bounds(dim, n, f64):
    """The pnd source's pressure lags the release (it answers compression, which takes steps
    to build): the bounds above reject the classical method's interior pressure and its
    accelerations, so they measure the projection, not the setup (measured, classical preset:
    2D H/20 p RMS 0.027, a RMS 0.44 g; 3D H/10 0.41, 0.82 g)."""
    m = onset.measure(dim, H / n, "classical")
    p_rms, floor, a_rms, top = BOUNDS[(dim, n)]
    assert m["p_rms"] > 2 * p_rms and m["a_rms"] > 2 * a_rms and m["top_rms"] > 2 * top, m


# the finer lattices' bounds, same columns (measured: 2D H/40 0.0029 / -0.006 / 0.010 / 0.016,
# 3D H/20 0.0064 / +0.006 / 0.022 / 0.012)
FINE_BOUNDS = {(2, 40): (0.004, 0.01, 0.015, 0.025), (3, 20): (0.01, 0.01, 0.03, 0.02)}


@pytest.mark.slow
def test_onset_errors_shrink_with_the_lattice(f64):
    """Halving l0 (2D H/20 -> H/40, 3D H/10 -> H/20) does not increase the interior acceleration
    error and shrinks the 3D pressure error at least 1.5-fold; the finer runs within tighter
    bounds than the default suite's."""
    for (dim, n), fine in (((2, 20), 40), ((3, 10), 20)):
        coarse, m = onset.measure(dim, H / n), onset.measure(dim, H / fine)
        assert m["a_rms"] <= coarse["a_rms"], (dim, coarse["a_rms"], m["a_rms"])
        if dim == 3:
            assert m["p_rms"] * 1.5 < coarse["p_rms"], (coarse["p_rms"], m["p_rms"])
        p_rms, floor, a_rms, top = FINE_BOUNDS[(dim, fine)]
        assert m["p_rms"] < p_rms and abs(m["floor_mean"]) < floor, m
        assert m["a_rms"] < a_rms and m["top_rms"] < top, m
