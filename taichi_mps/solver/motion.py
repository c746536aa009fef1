"""Prescribed rigid motion of a solid: its pose and velocity as functions of time (host side).

A motion moves a solid rigidly from where the scene built it.  With ``d(t)`` the displacement
of the pivot and ``R(t)`` the rotation about it (angle ``theta(t)`` about ``axis``; in 2D about
the normal to the plane), a particle built at ``x_ref`` is at

    x(t) = c + d(t) + R(t) (x_ref - c),     u(t) = d'(t) + omega(t) x (x(t) - c - d(t)),

``c`` the pivot where it was built and ``omega = theta'(t) axis`` (in 2D the scalar rate,
u = d' + theta' (-(y - c_y - d_y), x - c_x - d_x)).  Velocities are the exact time derivatives of
the same functions as the positions, so a wall carries the velocity its positions move with.

* :class:`SineMotion`: ``d = r(t) a sin(w t + phi)``, ``theta = r(t) theta_a sin(w t + phi)``,
  ``w = 2 pi / T``, with the ramp ``r(t) = (1 - cos(pi t / t_r)) / 2`` for ``t < t_r``, 1 after
  (a Hann window: r and r' continuous, so the solid starts from rest without a jump in velocity);
* the piston and flap wave makers (:func:`wave_maker`): a :class:`SineMotion` whose stroke gives
  a target wave height by Biesel's linear wave-maker theory (Biesel & Suquet 1951; Dean &
  Dalrymple 1991, *Water wave mechanics for engineers and scientists*, ch. 6): with k from the
  dispersion relation w^2 = g k tanh(k h), the wave height over the stroke S is

      piston:  H / S = 2 (cosh 2kh - 1) / (sinh 2kh + 2kh),
      flap (hinged at the bed, S the stroke at the still-water level):
               H / S = 4 (sinh kh / kh) (kh sinh kh - cosh kh + 1) / (sinh 2kh + 2kh);

* :class:`TableMotion`: samples ``t_k, d_k, theta_k`` joined by piecewise cubic Hermite
  interpolation with finite-difference slopes (Fritsch & Carlson 1980, SIAM J. Numer. Anal. 17:
  monotone, C1: positions and velocities continuous, no overshoot between samples); the slope at
  an end is one-sided.  Outside the table the run is refused (``covers``).
"""
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Pose:
    """Displacement ``d`` (dim), rotation matrix ``R`` (dim x dim), their rates ``u`` (dim) and
    ``omega`` (3: the angular velocity; in 2D (0, 0, theta'))."""

    d: np.ndarray
    R: np.ndarray
    u: np.ndarray
    omega: np.ndarray


def box_corners(pts: np.ndarray) -> np.ndarray:
    """The 2^d corners of the bounding box of ``pts`` (n, d): a rigid motion's extremes over the
    points (their positions, and |u| = |d' + omega x r|, convex in r) are at these."""
    lo, hi = pts.min(0), pts.max(0)
    d = pts.shape[1]
    return np.array([[hi[a] if (c >> a) & 1 else lo[a] for a in range(d)] for c in range(2 ** d)])


def rotation(dim: int, axis, theta: float) -> np.ndarray:
    """The rotation by ``theta`` (rad) about the unit ``axis`` (3D, Rodrigues) or in the plane (2D)."""
    c, s = math.cos(theta), math.sin(theta)
    if dim == 2:
        return np.array([[c, -s], [s, c]])
    k = np.asarray(axis, np.float64)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _pose(dim, axis, d, u, theta, rate) -> Pose:
    k = np.asarray(axis, np.float64) if dim == 3 else np.array([0.0, 0.0, 1.0])
    return Pose(np.asarray(d, np.float64), rotation(dim, k, theta), np.asarray(u, np.float64), rate * k)


class Motion:
    """A rigid motion (one class each below): ``pose(t)``, and whether it is defined at ``t``."""

    dim: int
    pivot: np.ndarray
    apply = "walls"   # or "frame": the run is in the solid's frame (the scene's [[motion]] apply)

    def pose(self, t: float) -> Pose:
        raise NotImplementedError

    def covers(self, t: float) -> bool:
        return True

    def acceleration(self, t: float, h: float = 1e-6):
        """(d'', Omega') at ``t``: central differences, half step ``h``, of the pose's own rates
        (one-sided at t = 0, where a motion starts)."""
        lo, hi = max(t - h, 0.0), t + h
        a, b = self.pose(lo), self.pose(hi)
        return (b.u - a.u) / (hi - lo), (b.omega - a.omega) / (hi - lo)

    def to_built(self, x: np.ndarray, t: float) -> np.ndarray:
        """Points ``x`` (n, dim) at time ``t`` in the frame the solid was built in:
        c + R^T (x - c - d), the inverse of :meth:`place`."""
        ps = self.pose(t)
        return self.pivot + (x - self.pivot - ps.d) @ ps.R

    def place(self, x_ref: np.ndarray, t: float):
        """(x, u) at ``t`` of the points built at ``x_ref`` (numpy (n, dim)): the reference the
        device kernel is tested against."""
        ps = self.pose(t)
        rel = (x_ref - self.pivot) @ ps.R.T
        x = self.pivot + ps.d + rel
        if self.dim == 2:
            u = ps.u + ps.omega[2] * np.stack([-rel[:, 1], rel[:, 0]], axis=1)
        else:
            u = ps.u + np.cross(ps.omega, rel)
        return x, u


class SineMotion(Motion):
    def __init__(self, dim, amplitude, rotation_amplitude_deg, pivot, axis, period, phase_deg, ramp):
        self.dim = int(dim)
        self.a = np.asarray(amplitude, np.float64)
        self.theta_a = math.radians(rotation_amplitude_deg)
        self.pivot = np.asarray(pivot, np.float64)
        self.axis = np.asarray(axis, np.float64) / np.linalg.norm(axis) if dim == 3 else None
        self.w = 2.0 * math.pi / float(period)
        self.phi = math.radians(phase_deg)
        self.ramp = float(ramp)

    def _ramp(self, t):
        if self.ramp <= 0.0 or t >= self.ramp:
            return 1.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0
        q = math.pi / self.ramp
        return 0.5 * (1.0 - math.cos(q * t)), 0.5 * q * math.sin(q * t)

    def pose(self, t: float) -> Pose:
        r, dr = self._ramp(t)
        s, c = math.sin(self.w * t + self.phi), math.cos(self.w * t + self.phi)
        f, df = r * s, dr * s + r * self.w * c
        return _pose(self.dim, self.axis, f * self.a, df * self.a, f * self.theta_a, df * self.theta_a)


def _pchip_slopes(t, y):
    """Fritsch-Carlson slopes of the samples ``y`` (n, m) at the knots ``t`` (n,)."""
    h = np.diff(t)[:, None]
    delta = np.diff(y, axis=0) / h
    m = np.zeros_like(y)
    if len(t) == 2:
        m[:] = delta[0]
        return m
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    a, b = delta[:-1], delta[1:]
    same = a * b > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        harm = (w1 + w2) / (w1 / a + w2 / b)
    m[1:-1] = np.where(same, harm, 0.0)
    # one-sided three-point ends, kept monotone (the shape-preserving choice of pchip codes)
    for end, (d0, d1, h0, h1) in ((0, (delta[0], delta[1], h[0], h[1])), (-1, (delta[-1], delta[-2], h[-1], h[-2]))):
        s = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        s = np.where(np.sign(s) != np.sign(d0), 0.0, s)
        s = np.where((np.sign(d0) != np.sign(d1)) & (np.abs(s) > np.abs(3 * d0)), 3 * d0, s)
        m[end] = s
    return m


class TableMotion(Motion):
    """``t`` (n,), ``disp`` (n, dim) in m, ``angle`` (n,) in degrees about ``pivot`` (and ``axis``)."""

    def __init__(self, dim, t, disp, angle_deg, pivot, axis):
        self.dim = int(dim)
        self.t = np.asarray(t, np.float64)
        self.y = np.column_stack([np.asarray(disp, np.float64).reshape(len(self.t), dim),
                                  np.radians(np.asarray(angle_deg, np.float64))])
        self.m = _pchip_slopes(self.t, self.y)
        self.pivot = np.asarray(pivot, np.float64)
        self.axis = np.asarray(axis, np.float64) / np.linalg.norm(axis) if dim == 3 else None

    def covers(self, t: float) -> bool:
        span = self.t[-1] - self.t[0]
        return self.t[0] - 1e-12 * span <= t <= self.t[-1] + 1e-9 * max(span, 1.0)

    def sample(self, t: float):
        """(value, rate) of the interpolant at ``t`` ((dim + 1,) each: d then theta)."""
        t = min(max(t, self.t[0]), self.t[-1])
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2))
        h = self.t[k + 1] - self.t[k]
        s = (t - self.t[k]) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        g00, g10, g01, g11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        y0, y1, m0, m1 = self.y[k], self.y[k + 1], self.m[k], self.m[k + 1]
        val = h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1
        rate = (g00 * y0 + g01 * y1) / h + g10 * m0 + g11 * m1
        return val, rate

    def pose(self, t: float) -> Pose:
        val, rate = self.sample(t)
        return _pose(self.dim, self.axis, val[:-1], rate[:-1], val[-1], rate[-1])


def wavenumber(period: float, depth: float, g: float = 9.81) -> float:
    """k of linear waves of ``period`` on ``depth``: w^2 = g k tanh(k h) (Newton from the deep-water k)."""
    w2 = (2.0 * math.pi / period) ** 2
    k = max(w2 / g, math.sqrt(w2 / (g * depth)))
    for _ in range(50):
        th = math.tanh(k * depth)
        f = g * k * th - w2
        df = g * th + g * k * depth * (1.0 - th * th)
        step = f / df
        k -= step
        if abs(step) <= 1e-15 * k:
            break
    return k


def biesel_ratio(kind: str, kh: float) -> float:
    """H / S of a ``"piston"`` or ``"flap"`` wave maker at ``kh`` (module docstring)."""
    s2, c2 = math.sinh(2 * kh), math.cosh(2 * kh)
    if kind == "piston":
        return 2.0 * (c2 - 1.0) / (s2 + 2 * kh)
    sh, ch = math.sinh(kh), math.cosh(kh)
    return 4.0 * (sh / kh) * (kh * sh - ch + 1.0) / (s2 + 2 * kh)


def wave_maker(kind, dim, wave_height, period, depth, ramp, pivot, axis, g=9.81) -> "SineMotion":
    """The paddle's motion for waves of ``wave_height`` and ``period`` travelling along +x on
    still ``depth``: a piston's stroke S = H / (H/S), or a flap hinged at ``pivot`` (on the bed)
    turning by atan(S / 2 h)."""
    kh = wavenumber(period, depth, g) * depth
    stroke = wave_height / biesel_ratio(kind, kh)
    if kind == "piston":
        amp = [0.5 * stroke] + [0.0] * (dim - 1)
        return SineMotion(dim, amp, 0.0, pivot, axis, period, 0.0, ramp)
    angle = math.degrees(math.atan(0.5 * stroke / depth))
    # the paddle's top moves along +x for a positive sine: clockwise in the x-y plane, a
    # positive turn about +y in 3D
    return SineMotion(dim, [0.0] * dim, -angle if dim == 2 else angle, pivot, axis, period, 0.0, ramp)
