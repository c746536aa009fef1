"""Jacobi preconditioner, M = D: the default on GPUs and for small systems; and the base
of every preconditioner (the hooks a preconditioner may leave empty).

``z = D^-1 r`` is computed inside the PCG's update loop, where it costs nothing extra; the
Jacobi preconditioner therefore adds nothing to it (``refines = False``).
"""
import taichi as ti


@ti.data_oriented
class Jacobi:
    name = "jacobi"
    refines = False          # z = D^-1 r as the PCG computes it is the whole preconditioner
    needs_entries = False    # works with a matrix-free operator (no stored pair weights)

    def prepare(self, op):
        """Host-side work before a solve (none here)."""

    @ti.func
    def setup(self, op: ti.template()):
        """Device-side work at the start of a solve (none here)."""

    @ti.func
    def apply(self, op: ti.template(), r: ti.template(), z: ti.template()):
        """Replace or add to z = D^-1 r (nothing here)."""

    def release(self):
        """Free fields (none here)."""
