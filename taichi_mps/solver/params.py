"""Resolved solver parameters, built mechanically from the declarations in
:mod:`~taichi_mps.solver.settings`.

:class:`SolverParams` is a frozen dataclass with ``dim``, ``l0`` and one field per
``[physics]`` and ``[numerics]`` setting (named by the setting's ``param`` where it has one:
``re_nd`` is ``re_nd_ratio`` here, the radius itself being the property ``re_nd``).  Its
defaults, ranges and rules are the declarations', so a Python caller and a scene file get
the same checks and the same messages.  Nothing here is written twice.
"""
import dataclasses
import math
from dataclasses import replace

from ..errors import SettingError
from ..mps.weights import lattice_constants, wendland_n0
from ..options import check_fields, declared
from .methods import METHODS, method_settings
from .settings import Numerics, Physics, check_rules

# fluid + wall particles from which ``auto`` picks the two-level preconditioner (with the
# solve in one launch the measured crossover lies between 384 and 722; BENCHMARKS.md entry 18)
TWOLEVEL_MIN_UNKNOWNS = 600

_SECTIONS = (Physics, Numerics)
_PREFIX = {Physics: "physics", Numerics: "numerics"}
# scene key -> parameter name, where they differ (re_nd -> re_nd_ratio)
_PARAM = {name: f.metadata["param"] for name, f in declared(Numerics).items() if f.metadata.get("param")}


def _param_fields():
    out = []
    for sec in _SECTIONS:
        for name, f in declared(sec).items():
            out.append((f.metadata.get("param") or name, f.type, dataclasses.field(default=f.default)))
    return out


class _Resolved:
    """Checks, resolved defaults and the derived quantities of :class:`SolverParams`."""

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise SettingError("particles.dim", f"particles.dim = {self.dim!r}: expected 2 or 3")
        if not (isinstance(self.l0, (int, float)) and self.l0 > 0 and math.isfinite(self.l0)):
            raise SettingError("particles.l0", f"particles.l0 = {self.l0!r}: expected a positive number")
        check_fields(self, _SECTIONS, _PREFIX.get)
        if self.method != "default":
            # a preset is applied by for_method (or a scene): refuse one that is only a label
            defaults = declared(Numerics)
            moved = [k for k, v in method_settings(self.method).items() if v != defaults[k].default]
            if moved and all(getattr(self, _PARAM.get(k, k)) == defaults[k].default for k in moved):
                raise SettingError("numerics.method", f'numerics.method = "{self.method}" is applied by '
                                                      f'SolverParams.for_method("{self.method}", dim, l0, ...)')
        check_rules(self.dim, self.gravity, self)
        if not self.gravity:
            object.__setattr__(self, "gravity", (0.0,) * (self.dim - 1) + (-9.81,))
        object.__setattr__(self, "gravity", tuple(float(c) for c in self.gravity))
        # a setting whose default is another's value; with_ re-resolves it
        defaulted = []
        if self.gamma is None:
            object.__setattr__(self, "gamma", 0.2 if self.source == "pnd" else 0.05)
            defaulted.append("gamma")
        object.__setattr__(self, "_defaulted", tuple(defaulted))

    @classmethod
    def from_sections(cls, dim, l0, physics: Physics, numerics: Numerics) -> "SolverParams":
        """The parameters of a scene's [particles], [physics] and [numerics] sections."""
        kw = {}
        for sec, obj in ((Physics, physics), (Numerics, numerics)):
            for name, f in declared(sec).items():
                kw[f.metadata.get("param") or name] = getattr(obj, name)
        return cls(dim=dim, l0=l0, **kw)

    @classmethod
    def for_method(cls, method: str, dim: int, l0: float, **kw) -> "SolverParams":
        """The parameters of ``numerics.method`` preset ``method``
        (:mod:`~taichi_mps.solver.methods`), ``kw`` (parameter names) overriding it.
        ``SolverParams(...)`` itself is the ``default`` method."""
        if method not in METHODS:
            raise SettingError("numerics.method", f'numerics.method = "{method}": expected one of '
                                                  + ", ".join(METHODS))
        preset = {_PARAM.get(k, k): v for k, v in method_settings(method).items()}
        return cls(dim=dim, l0=l0, method=method, **{**preset, **kw})

    def with_(self, **kw) -> "SolverParams":
        """A copy with ``kw`` changed; a setting left at its resolved default (gamma after
        source) follows the setting it defaults to."""
        for name in self._defaulted:
            kw.setdefault(name, None)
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
    def re_inner(self) -> float:
        """The radius the neighbour list's inner section serves: max(re_nd, re_grad) where it
        is below re_max (2.1 against 3.1 l0 by default), else 0 (no inner section)."""
        small = max(self.re_nd, self.re_grad)
        return small if small < self.re_max - 1e-12 * self.l0 else 0.0

    @property
    def skin(self) -> float:
        return self.skin_ratio * self.l0

    @property
    def n0_nd(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_nd).n0

    @property
    def n0_smooth(self) -> float:
        """The lattice's smooth density at re_lap (``pnd_kernel = "wendland"``)."""
        return wendland_n0(self.dim, self.l0, self.re_lap)

    @property
    def n0_grad(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_grad).n0

    @property
    def n0_lap(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_lap).n0

    @property
    def lam_lap(self) -> float:
        return lattice_constants(self.dim, self.l0, self.re_lap).lam

    def resolved_preconditioner(self, device_arch: str, unknowns: int = TWOLEVEL_MIN_UNKNOWNS) -> str:
        """``auto``: the two-level preconditioner on a CPU backend with stored pair weights
        and at least ``TWOLEVEL_MIN_UNKNOWNS`` fluid + wall particles (``unknowns``),
        Jacobi otherwise.

        Measured (BENCHMARKS.md, entries 8 and 18): two-level PCG needs ~25 iterations at
        every size from 584 to 125k particles, Jacobi 37 to 315; with the whole solve in one
        launch the step is faster with it from 722 fluid + wall particles (3.25-3.31 vs
        3.50-3.82 ms) and level at 384 (2.37-3.36 vs 2.26-2.64 ms).  Its coarse
        factorisation and solves are serial: no use on a GPU."""
        if self.preconditioner != "auto":
            return self.preconditioner
        cpu = device_arch in ("x64", "arm64")
        return "twolevel" if self.pair_weights and cpu and unknowns >= TWOLEVEL_MIN_UNKNOWNS else "jacobi"

    def tolerance(self, precision: str) -> float:
        if self.cg_tol is not None:
            return self.cg_tol
        # f32: the true residual of these systems bottoms out at 4-7e-6 (measured on a
        # 2D tank, restarts included), so 1e-6 is unattainable once it is the criterion
        return 1e-9 if precision == "f64" else 1e-5


SolverParams = dataclasses.make_dataclass(
    "SolverParams", [("dim", int), ("l0", float)] + _param_fields(), bases=(_Resolved,), frozen=True,
    namespace={"__module__": __name__})
SolverParams.__doc__ = """Parameters of the MPS step: ``dim``, ``l0`` and every [physics] and
[numerics] setting (see :mod:`~taichi_mps.solver.settings` for each one's meaning, default
and range; ``SolverParams(dim=2, l0=0.01, source="pnd")`` is the default method with one key
changed, ``SolverParams.for_method("classical", dim=2, l0=0.01)`` a named method)."""
