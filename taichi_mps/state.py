"""Particle state: struct-of-arrays Taichi fields with a fixed capacity.

The state knows nothing of the solver: it holds position ``x``, velocity ``v``, pressure
``p``, number density ``n`` and ``kind`` per particle, and converts to and from numpy.
Slots past the particles loaded are ``REMOVED`` and take part in nothing.
"""

import enum

import numpy as np
import taichi as ti

from . import backend


class Kind(enum.IntEnum):
    """Particle kinds.  WALL particles are pressure unknowns; DUMMY only fill number density."""

    FLUID = 0
    WALL = 1
    DUMMY = 2
    REMOVED = 3


FLUID, WALL, DUMMY, REMOVED = (int(k) for k in Kind)

# Neighbour masks: bit k set means particles of kind k are neighbours.
M_FLUID = 1 << FLUID
M_WALL = 1 << WALL
M_DUMMY = 1 << DUMMY
M_SOLVE = M_FLUID | M_WALL          # particles that carry pressure
M_ALL = M_FLUID | M_WALL | M_DUMMY  # every particle present


@ti.data_oriented
class ParticleState(backend.FieldOwner):
    """Fields of ``capacity`` particles in ``dim`` dimensions."""

    def __init__(self, capacity: int, dim: int):
        if dim not in (2, 3):
            raise ValueError(f"dim = {dim!r}: expected 2 or 3")
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.capacity = int(capacity)
        self.dim = int(dim)
        fb = self._open_fields()
        self.x = ti.Vector.field(dim, float)
        self.v = ti.Vector.field(dim, float)
        self.p = ti.field(float)
        self.n = ti.field(float)
        self.kind = ti.field(ti.i32)
        fb.dense(ti.i, self.capacity).place(self.x, self.v, self.p, self.n, self.kind)
        self._close_fields()
        self.kind.fill(REMOVED)

    def load(self, x, kind, v=None, p=None):
        """Load particles from numpy: ``x`` (N, dim), ``kind`` (N,), optional ``v``, ``p``."""
        x = np.asarray(x, dtype=np.float64)
        kind = np.asarray(kind)
        n = x.shape[0]
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"x must have shape (N, {self.dim}), got {x.shape}")
        if kind.shape != (n,):
            raise ValueError(f"kind must have shape ({n},), got {kind.shape}")
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the capacity {self.capacity}")
        real = backend.np_real()
        full_x = np.zeros((self.capacity, self.dim), real)
        full_x[:n] = x
        full_k = np.full(self.capacity, REMOVED, np.int32)
        full_k[:n] = kind
        full_v = np.zeros((self.capacity, self.dim), real)
        if v is not None:
            full_v[:n] = np.asarray(v).reshape(n, self.dim)
        full_p = np.zeros(self.capacity, real)
        if p is not None:
            full_p[:n] = np.asarray(p).reshape(n)
        self.x.from_numpy(full_x)
        self.v.from_numpy(full_v)
        self.p.from_numpy(full_p)
        self.n.fill(0)
        self.kind.from_numpy(full_k)

    def to_numpy(self) -> dict:
        """Copies of every field as numpy arrays (for I/O and tests; not for the step)."""
        return {
            "x": self.x.to_numpy(),
            "v": self.v.to_numpy(),
            "p": self.p.to_numpy(),
            "n": self.n.to_numpy(),
            "kind": self.kind.to_numpy(),
        }

    def counts(self) -> dict:
        k = self.kind.to_numpy()
        return {kk.name.lower(): int((k == kk).sum()) for kk in Kind}
