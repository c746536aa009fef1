"""Wave absorption: damping (sponge) zones that relax the fluid's velocity to rest.

In a zone ``lo..hi`` whose strength ramps along ``axis`` from the zone's entry ``start`` to
its far end ``end``, each step multiplies a fluid particle's velocity by

    exp(-sigma(s) dt),   sigma(s) = rate s^2,   s = clamp((x_axis - start) / (end - start), 0, 1),

a sponge layer (Israeli & Orszag 1981, J. Comput. Phys. 41) with a quadratic ramp, as the damping
zones of particle codes use it (Altomare et al. 2017, Coast. Eng. 127): a wave entering the zone
meets a resistance that grows smoothly, so little of it is reflected from the zone's start, and
it is spent before the far wall.  Applied after the pressure correction; positions are untouched.  The zone only removes kinetic energy: the energy
check E - E0 - W <= 0 holds with it.
"""
import taichi as ti

from .. import backend
from ..state import FLUID


@ti.data_oriented
class Sponge:
    """``zones``: list of (lo, hi, axis, start, end, rate): the box, the ramp's axis and its
    start and end coordinates along it, the largest rate sigma (1/s)."""

    def __init__(self, state, zones):
        self.state = state
        self.capacity = state.capacity
        self.dim = state.dim
        self.serial_cheap = backend.serial_cheap_loops()
        self.zones = [(tuple(float(c) for c in lo), tuple(float(c) for c in hi), int(axis), float(start),
                       float(end), float(rate)) for lo, hi, axis, start, end, rate in zones]

    @ti.kernel
    def damp(self, dt: float):
        """u *= exp(-rate s^2 dt) for fluid particles in each zone."""
        ti.loop_config(serialize=self.serial_cheap)
        for i in range(self.capacity):
            if self.state.kind[i] == FLUID:
                x = self.state.x[i]
                for z in ti.static(self.zones):
                    inside = True
                    for k in ti.static(range(self.dim)):
                        if not (x[k] >= z[0][k] and x[k] <= z[1][k]):
                            inside = False
                    if inside:
                        s = ti.min(ti.max((x[z[2]] - z[3]) / (z[4] - z[3]), 0.0), 1.0)
                        self.state.v[i] *= ti.exp(-z[5] * s * s * dt)
