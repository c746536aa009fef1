"""Resolved solver parameters: physics, radii, lattice constants and numerical switches.

This is what the solver consumes.  Scene files are parsed and validated elsewhere and
turned into one of these; every number here is already checked and in SI units.
"""
import math
from dataclasses import dataclass, replace
from typing import Optional, Tuple

from .weights import lattice_constants

SOURCES = ("pnd", "divergence", "mixed")
GRADIENTS = ("standard", "corrected")


# fluid + wall particles from which ``auto`` picks the two-level preconditioner (the
# measured crossover lies between 1,698 and 5,888; BENCHMARKS.md entry 8)
TWOLEVEL_MIN_UNKNOWNS = 3000


@dataclass(frozen=True)
class SolverParams:
    """Parameters of the MPS step (defaults: the best method measured, see README)."""

    dim: int
    l0: float
    rho: float = 1000.0
    nu: float = 1.0e-6
    gravity: Tuple[float, ...] = ()
    # radii as multiples of l0
    re_nd_ratio: float = 2.1
    re_grad_ratio: float = 2.1
    re_lap_ratio: float = 3.1
    # free surface: n* < beta n0; optional neighbour-count criterion (0 = off)
    beta: float = 0.97
    surface_count_ratio: float = 0.0
    # PPE
    source: str = "mixed"
    source_gradient: str = "corrected"
    pressure_gradient: str = "corrected"
    gamma: Optional[float] = None      # None: 0.2 for pnd, 0.05 for mixed
    compressibility: float = 0.0
    clamp_negative: bool = True
    cg_tol: Optional[float] = None     # None: 1e-9 in f64, 1e-6 in f32
    cg_max_iter: int = 2000
    guard: float = 1.0e-3              # det C / (tr C/d)^d below which eq. (17) falls back to (1)
    pair_weights: bool = True          # keep PPE weights per neighbour pair: faster CG, more memory
    # Verlet skin of the neighbour list, in l0: the list holds pairs within re_max + skin and
    # is rebuilt only once some particle has moved skin/2 since the last build (0: every step)
    skin_ratio: float = 0.3
    # CG preconditioner: "jacobi", "ssor" (serial sweeps: 2-4x fewer iterations in 2D, not a
    # win in every measured case), "twolevel" (Jacobi plus a coarse correction on the grid
    # cells: ~25 iterations at every size measured) or "auto" (default): twolevel on the CPU
    # with stored pair weights for TWOLEVEL_MIN_UNKNOWNS or more fluid + wall particles,
    # Jacobi otherwise (small systems; a GPU, where the coarse solve would run serially)
    preconditioner: str = "auto"
    ssor_omega: float = 1.7
    # collision model (Koshizuka's): on by default -- without it a spray particle landing on
    # a wall at metres per second penetrates it and the step blows up (measured, README)
    collision: bool = True
    collision_ratio: float = 0.5
    restitution: float = 0.2
    # time step: fixed dt, or adaptive with dt <= dt (as maximum) when courant > 0
    dt: float = 1.0e-3
    courant: float = 0.0
    viscous_number: float = 0.125

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim = {self.dim!r}: expected 2 or 3")
        if not (self.l0 > 0 and math.isfinite(self.l0)):
            raise ValueError(f"l0 = {self.l0!r}: expected a positive number")
        if not self.gravity:
            g = (0.0, -9.81) if self.dim == 2 else (0.0, 0.0, -9.81)
            object.__setattr__(self, "gravity", g)
        if len(self.gravity) != self.dim:
            raise ValueError(f"gravity must have {self.dim} components, got {self.gravity!r}")
        if self.source not in SOURCES:
            raise ValueError(f"source = {self.source!r}: expected one of {', '.join(SOURCES)}")
        for name in ("source_gradient", "pressure_gradient"):
            if getattr(self, name) not in GRADIENTS:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected one of {', '.join(GRADIENTS)}")
        if self.preconditioner not in ("auto", "jacobi", "ssor", "twolevel"):
            raise ValueError(f"preconditioner = {self.preconditioner!r}: expected one of auto, jacobi, ssor, twolevel")
        if self.preconditioner in ("ssor", "twolevel") and not self.pair_weights:
            raise ValueError(f"preconditioner = {self.preconditioner!r} needs pair_weights = True "
                             "(it reads the stored weights)")
        if not 0.0 <= self.skin_ratio <= 2.0:
            raise ValueError(f"skin_ratio = {self.skin_ratio!r}: expected 0 <= skin <= 2 (in l0)")
        if not 0.0 < self.ssor_omega < 2.0:
            raise ValueError(f"ssor_omega = {self.ssor_omega!r}: expected 0 < omega < 2")
        if self.gamma is None:
            object.__setattr__(self, "gamma", 0.2 if self.source == "pnd" else 0.05)
        for name in ("rho", "dt", "re_nd_ratio", "re_grad_ratio", "re_lap_ratio", "beta"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r}: expected a positive number")
        if self.nu < 0 or self.courant < 0 or self.compressibility < 0 or self.gamma < 0:
            raise ValueError("nu, courant, compressibility and gamma must be non-negative")

    def with_(self, **kw) -> "SolverParams":
        return replace(self, **kw)

    # derived -------------------------------------------------------------------------------
    @property
    def re_nd(self) -> float:
        return self.re_nd_ratio * self.l0

    @property
    def re_grad(self) -> float:
        return self.re_grad_ratio * self.l0

    @property
    def re_lap(self) -> float:
        return self.re_lap_ratio * self.l0

    @property
    def re_max(self) -> float:
        return max(self.re_nd, self.re_grad, self.re_lap)

    @property
    def skin(self) -> float:
        return self.skin_ratio * self.l0

    @property
    def n0_nd(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_nd).n0

    @property
    def n0_grad(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_grad).n0

    @property
    def n0_lap(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_lap).n0

    @property
    def lam_lap(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_lap).lam

    @property
    def surface_count_min(self) -> int:
        if self.surface_count_ratio <= 0:
            return 0
        return int(math.ceil(self.surface_count_ratio * lattice_constants(self.dim, self.l0, self.re_nd).count))

    def resolved_preconditioner(self, device_arch: str, unknowns: int = TWOLEVEL_MIN_UNKNOWNS) -> str:
        """``auto``: the two-level preconditioner on a CPU backend with stored pair weights
        and at least ``TWOLEVEL_MIN_UNKNOWNS`` fluid + wall particles (``unknowns``),
        Jacobi otherwise.

        Measured (BENCHMARKS.md, entry 8): two-level PCG needs ~25 iterations at every size
        from 584 to 125k particles, Jacobi 37 to 315; the step is 2.2x faster with it at
        5,888 fluid + wall particles in 2D and 1.1-1.8x in every 3D case, but slower at
        1,698 (18.5 vs 16.7 ms) and 384 (8.0 vs 4.5 ms), where Jacobi's few cheap
        iterations beat the coarse solve's fixed cost.  Its coarse factorisation and
        solves are serial: no use on a GPU."""
        if self.preconditioner != "auto":
            return self.preconditioner
        cpu = device_arch in ("x64", "arm64")
        return "twolevel" if self.pair_weights and cpu and unknowns >= TWOLEVEL_MIN_UNKNOWNS else "jacobi"

    def tolerance(self, precision: str) -> float:
        if self.cg_tol is not None:
            return self.cg_tol
        return 1e-9 if precision == "f64" else 1e-6
