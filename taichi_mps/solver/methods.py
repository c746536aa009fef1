"""Methods by name: ``numerics.method`` presets.

A preset is a complete method: the ``[numerics]`` values it sets, every other key at its
declared default (:mod:`~taichi_mps.solver.settings`).  Keys given explicitly in a scene,
with ``--set`` or to :meth:`~taichi_mps.solver.params.SolverParams.for_method` override the
preset's.  Validation harnesses, tests and benchmarks name a preset here; none writes its own
dictionary of method keys.  Modelled on PySPH's ``SchemeChooser``.
"""
from dataclasses import dataclass, field
from typing import Dict


@dataclass(frozen=True)
class Method:
    summary: str                      # one line, with its source
    settings: Dict[str, object] = field(default_factory=dict)


# Iribe & Nakaza's cases as §4(2) ran them: the correction wherever the moment matrix is
# invertible (guard 1e-3, where the method has one), Koshizuka's collision at 0.5 l0 (mps.md), no shifting, no cone.
_SEED = dict(collision_model="koshizuka", collision_ratio=0.5, shifting=False, surface_cone=False)

METHODS = {
    "default": Method(
        "mixed source with the corrected gradient in the source and the force (guard 0.99), dynamic "
        "collision, particle shifting (Lind et al. 2012 with OPS), scan cone (Marrone et al. 2010)"),
    "classical": Method(
        "Koshizuka & Oka (1996) MPS as MPS-Basic runs it (input/dambreak/settings.yml): pnd source "
        "gamma 0.2, standard gradients, Koshizuka's collision at 0.5 l0, re 3.1 / 2.1 / 3.1 l0",
        dict(source="pnd", gamma=0.2, pressure_gradient="standard", re_nd=3.1, re_grad=2.1, re_lap=3.1,
             beta=0.97, compressibility=0.45e-9, collision=True, collision_model="koshizuka",
             collision_ratio=0.5, restitution=0.2, shifting=False, surface_cone=False)),
    "iribe_nakaza_1": Method(
        "Iribe & Nakaza case 1: pnd source (eq. 21 as printed, gamma 1), standard force (eq. 1)",
        dict(source="pnd", gamma=1.0, pressure_gradient="standard", **_SEED)),
    "iribe_nakaza_2": Method(
        "Iribe & Nakaza case 2: divergence source (eq. 22) with the standard gradient, standard force",
        dict(source="divergence", source_gradient="standard", pressure_gradient="standard", **_SEED)),
    "iribe_nakaza_3": Method(
        "Iribe & Nakaza case 3: divergence source with the corrected gradient (eqs. 22, 17), standard force",
        dict(source="divergence", source_gradient="corrected", pressure_gradient="standard", guard=1e-3,
             **_SEED)),
    "corrected_surface": Method(
        "the default with the corrected force up to the free surface (guard 1e-3; eq. 1 where min eig(d C/n0) "
        "< 0.4), Wendland's density in the pnd term and the surface particles at p = rho (-g . n) l0/2",
        dict(guard=1e-3, force_support=0.4, pnd_kernel="wendland", surface_pressure="hydrostatic")),
}

NAMES = tuple(METHODS)


def method_settings(name: str) -> Dict[str, object]:
    """The ``[numerics]`` keys preset ``name`` sets (a copy)."""
    return dict(METHODS[name].settings)
