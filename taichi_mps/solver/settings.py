"""Every solver setting, declared once: the ``[physics]``, ``[numerics]`` and ``[health]``
sections of a scene file.

Each field carries its type, default, range or choices and documentation (see
:func:`taichi_mps.options.spec`).  From these declarations come: the scene checks (with the
key path in every message), :class:`~taichi_mps.solver.params.SolverParams` (built
mechanically, field by field), its checks for Python callers, and the settings tables of
``scenes/README.md``.  Adding a ``[numerics]`` setting is one field here plus its use.

Cross-field rules live in :func:`check_rules` and :func:`check_given`; they raise
:class:`~taichi_mps.errors.SettingError` naming the key.  :func:`with_method` fills in a
``numerics.method`` preset (:mod:`.methods`) under the keys a scene gives.
"""
from dataclasses import dataclass
from typing import List, Optional

from ..errors import SettingError
from ..options import spec
from .methods import METHODS, NAMES as METHOD_NAMES, method_settings

SOURCES = ("pnd", "divergence", "mixed", "hs", "ecs")
GRADIENTS = ("standard", "corrected")
PND_KERNELS = ("mps", "wendland")
SURFACE_PRESSURES = ("zero", "hydrostatic", "extrapolated")
PRESSURE_GRADIENTS = ("standard", "corrected", "symmetric", "adjoint")
PRECONDITIONERS = ("auto", "jacobi", "ssor", "twolevel")
POLICIES = ("stop", "warn")
COLLISION_MODELS = ("koshizuka", "dynamic")


@dataclass
class Physics:
    rho: float = spec(1000.0, kind=float, lo=0.0, lo_open=True, units="kg/m^3", doc="density")
    nu: float = spec(1.0e-6, kind=float, lo=0.0, units="m^2/s", doc="kinematic viscosity")
    gravity: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m/s^2",
                                          doc="gravity; default -9.81 on the last axis")


@dataclass
class Numerics:
    method: str = spec("default", kind=str, choices=METHOD_NAMES, group="method",
                       doc="a whole method by name (solver/methods.py); the keys below override it")
    # time step
    dt: float = spec(1.0e-3, kind=float, lo=0.0, lo_open=True, units="s", group="time step",
                     doc="time step, or its maximum with courant > 0")
    courant: float = spec(0.2, kind=float, lo=0.0, hi=1.0, group="time step",
                          doc="adaptive time step: dt <= C l0 / max|u| and C sqrt(l0/|g|); 0: a fixed dt")
    viscous_number: float = spec(0.125, kind=float, lo=0.0, lo_open=True, hi=1.0, group="time step",
                                 doc="adaptive time step: dt <= this x l0^2 / nu")
    # kernel radii
    re_nd: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_nd_ratio", group="radii",
                        doc="radius of the number density, in l0")
    re_grad: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_grad_ratio", group="radii",
                          doc="radius of the gradient and divergence, in l0")
    re_lap: float = spec(3.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_lap_ratio", group="radii",
                         doc="radius of the Laplacian, in l0")
    # surface detection
    beta: float = spec(0.97, kind=float, lo=0.0, lo_open=True, hi=1.0, group="surface detection",
                       doc="free surface where n* < beta n0 (Koshizuka & Oka 1996)")
    surface_pressure: str = spec("zero", kind=str, choices=SURFACE_PRESSURES, group="surface detection",
                                 doc="Dirichlet value of a free-surface particle: zero (Koshizuka & Oka 1996); "
                                     "hydrostatic, rho (-g . n) l0/2, the still value half a spacing inside the surface; "
                                     "extrapolated, -n . grad p l0/2 of the last step's p, at most the hydrostatic value")
    surface_cone: bool = spec(True, kind=bool, group="surface detection",
                              doc="keep a particle interior if its scan cone holds a neighbour (Marrone et al. 2010, §3.2)")
    # PPE source
    source: str = spec("mixed", kind=str, choices=SOURCES, group="PPE source",
                       doc="pnd (eq. 21), divergence (eq. 22), mixed (Tanaka & Masunaga 2010), "
                           "hs (Khayyer & Gotoh 2009), ecs (Khayyer & Gotoh 2011)")
    source_gradient: str = spec("corrected", kind=str, choices=GRADIENTS, group="PPE source",
                                doc="gradient of the source's divergence: standard (eq. 1) or corrected (eq. 17)")
    gamma: Optional[float] = spec(None, kind=float, lo=0.0, hi=1.0, optional=True, group="PPE source",
                                  doc="relaxation of the pnd term; default 0.2 (pnd) / 0.05 (mixed)")
    pnd_kernel: str = spec("mps", kind=str, choices=PND_KERNELS, group="PPE source",
                           doc="density of the pnd term: mps (re/r - 1 at re_nd) or wendland (Wendland 1995 "
                               "C2 at re_lap, little biased by particle disorder)")
    compressibility: float = spec(0.0, kind=float, lo=0.0, hi=1.0, units="1/Pa", group="PPE source",
                                  doc="quasi-compressible PPE diagonal term c rho/dt^2 p (as MPS-Basic)")
    clamp_negative: bool = spec(True, kind=bool, group="PPE source",
                                doc="clamp negative pressure to 0 after the solve")
    # pressure force
    pressure_gradient: str = spec("corrected", kind=str, choices=PRESSURE_GRADIENTS, group="pressure force",
                                  doc="standard (eq. 1) or corrected (eq. 17) on p - p-hat_i; symmetric "
                                      "(Khayyer & Gotoh 2008); adjoint (minus the source divergence's adjoint)")
    guard: float = spec(0.99, kind=float, lo=0.0, hi=1.0, group="pressure force",
                        doc="det C / (tr C/d)^d below which the corrected gradient falls back to eq. 1")
    force_support: float = spec(0.0, kind=float, lo=0.0, hi=1.0, group="pressure force",
                                doc="the corrected force falls back to eq. 1 where min eig(d C/n0) is below this "
                                    "(half a neighbourhood: 0.5); 0: off")
    # linear solver
    cg_tol: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, hi=1.0, optional=True,
                                   group="linear solver",
                                   doc="relative residual of the pressure solve; default 1e-9 (f64) / 1e-5 (f32)")
    cg_max_iter: int = spec(2000, kind=int, lo=1, hi=10**7, group="linear solver",
                            doc="iterations per pressure solve")
    preconditioner: str = spec("auto", kind=str, choices=PRECONDITIONERS, group="linear solver",
                               doc="auto: twolevel on the CPU from 600 unknowns, else jacobi (BENCHMARKS.md)")
    ssor_omega: float = spec(1.7, kind=float, lo=0.0, lo_open=True, hi=2.0, hi_open=True, group="linear solver",
                             doc="SSOR relaxation factor")
    pair_weights: bool = spec(True, kind=bool, group="linear solver",
                              doc="keep the PPE matrix (each unknown pair's column and weight): a faster CG for more memory")
    skin: float = spec(0.3, kind=float, lo=0.0, hi=2.0, param="skin_ratio", group="linear solver",
                       doc="Verlet skin of the neighbour list in l0 (0: rebuilt twice every step)")
    # particle shifting
    shifting: bool = spec(True, kind=bool, group="shifting",
                          doc="particle shifting (Lind et al. 2012) with OPS at the surface (Khayyer et al. 2017)")
    shifting_coefficient: float = spec(0.5, kind=float, lo=0.0, lo_open=True, hi=20.0, group="shifting",
                                       doc="A of the shift dr = -A l0 |u| dt grad C (Lind et al. 2012)")
    shifting_max: float = spec(0.2, kind=float, lo=0.0, lo_open=True, hi=1.0, group="shifting",
                               doc="largest shift per step, in l0")
    # collision
    collision: bool = spec(True, kind=bool, group="collision",
                           doc="the collision model of collision_model")
    collision_model: str = spec("dynamic", kind=str, choices=COLLISION_MODELS, group="collision",
                                doc="koshizuka (Koshizuka et al. 1998); dynamic: fluid pairs by Jandaghian & "
                                    "Shakibaeinia (2020), walls by koshizuka")
    collision_ratio: float = spec(0.8, kind=float, lo=0.0, lo_open=True, hi=1.0, group="collision",
                                  doc="collision distance of the koshizuka model, in l0")
    restitution: float = spec(0.2, kind=float, lo=0.0, hi=1.0, group="collision",
                              doc="collision restitution coefficient")


@dataclass
class Health:
    nonfinite: str = spec("stop", kind=str, choices=POLICIES, doc="NaN/Inf in x, u or p")
    courant: str = spec("stop", kind=str, choices=POLICIES, doc="Courant number above courant_limit")
    courant_limit: float = spec(1.0, kind=float, lo=0.0, lo_open=True, doc="max |u| dt / l0")
    move: str = spec("stop", kind=str, choices=POLICIES, doc="a displacement above max_move")
    max_move: float = spec(1.0, kind=float, lo=0.0, lo_open=True, doc="largest displacement per step, in l0")
    cg: str = spec("stop", kind=str, choices=POLICIES, doc="cg_failures unconverged solves in a row")
    cg_failures: int = spec(5, kind=int, lo=1, doc="consecutive unconverged solves")
    lost: str = spec("stop", kind=str, choices=POLICIES, doc="more than lost_fraction of the fluid lost")
    lost_fraction: float = spec(0.01, kind=float, lo=0.0, hi=1.0, doc="of the initial fluid")
    energy: str = spec("warn", kind=str, choices=POLICIES,
                       doc="the fluid's mechanical energy rose above energy_growth_limit (a gravity-driven "
                           "flow can only lose it)")
    energy_growth_limit: float = spec(0.01, kind=float, lo=0.0,
                                      doc="E - E0 as a fraction of the potential energy the fluid releases "
                                          "settling flat in its tank (probes.csv energy_growth)")
    speed: str = spec("warn", kind=str, choices=POLICIES, doc="a fluid particle faster than speed_limit")
    speed_limit: float = spec(2.5, kind=float, lo=0.0, lo_open=True,
                              doc="max |u| in units of sqrt(2 g H), H the initial fluid's height span")
    retries: int = spec(4, kind=int, lo=0, hi=20, doc="dt halvings per step with adaptive dt")
    min_dt_ratio: float = spec(1e-3, kind=float, lo=0.0, hi=1.0,
                               doc="adaptive dt below this fraction of numerics.dt: blown up (stops)")


def check_rules(dim, physics_gravity, numerics):
    """The combinations the declarations alone cannot express.

    ``numerics`` is anything with the [numerics] attributes (a :class:`Numerics` or the
    solver parameters, through the ``param`` names)."""
    def get(name):
        f = Numerics.__dataclass_fields__[name]
        return getattr(numerics, f.metadata.get("param") or name)

    if physics_gravity is not None and len(physics_gravity) and len(physics_gravity) != dim:
        raise SettingError("physics.gravity", f"physics.gravity = {list(physics_gravity)!r}: expected an "
                                              f"array of {dim} numbers (dim = {dim})")
    pre = get("preconditioner")
    if pre in ("ssor", "twolevel") and not get("pair_weights"):
        raise SettingError("numerics.preconditioner",
                           f'numerics.preconditioner = "{pre}" needs numerics.pair_weights = true '
                           f'(it reads the stored pair weights); use "jacobi" or "auto" without them')


def _corrected_anywhere(get):
    divergence = get("source") in ("divergence", "mixed") or get("pressure_gradient") == "adjoint"
    return (get("shifting") or get("pressure_gradient") == "corrected"
            or (divergence and get("source_gradient") == "corrected"))


# [numerics] keys that act only under other keys' values: (key, acts(get), where it acts)
DEPENDENT = (
    ("gamma", lambda get: get("source") in ("pnd", "mixed"), 'numerics.source = "pnd" or "mixed"'),
    ("pnd_kernel", lambda get: get("source") in ("pnd", "mixed"), 'numerics.source = "pnd" or "mixed"'),
    ("source_gradient", lambda get: get("source") in ("divergence", "mixed") or get("pressure_gradient") == "adjoint",
     'numerics.source = "divergence" or "mixed", or numerics.pressure_gradient = "adjoint"'),
    ("guard", _corrected_anywhere,
     'a corrected gradient (numerics.pressure_gradient = "corrected", numerics.source_gradient = '
     '"corrected" with a divergence source, or numerics.shifting = true)'),
    ("force_support", lambda get: get("pressure_gradient") == "corrected", 'numerics.pressure_gradient = "corrected"'),
    ("viscous_number", lambda get: get("courant") > 0, "numerics.courant > 0"),
    ("ssor_omega", lambda get: get("preconditioner") == "ssor", 'numerics.preconditioner = "ssor"'),
    ("shifting_coefficient", lambda get: get("shifting"), "numerics.shifting = true"),
    ("shifting_max", lambda get: get("shifting"), "numerics.shifting = true"),
    ("collision_model", lambda get: get("collision"), "numerics.collision = true"),
    ("collision_ratio", lambda get: get("collision"), "numerics.collision = true"),
    ("restitution", lambda get: get("collision"), "numerics.collision = true"),
)


def with_method(table):
    """A raw ``[numerics]`` table with its ``method`` preset's keys filled in where the table
    does not give them (a name that is not a preset is left for the declarations to refuse)."""
    name = table.get("method", "default")
    if not isinstance(name, str) or name not in METHODS:
        return dict(table)
    return {**method_settings(name), **table}


def check_given(numerics, given):
    """A key given explicitly (``given``: the [numerics] keys of the scene file and ``--set``)
    at a value other than its method's, that cannot act under the resolved values, is an error
    naming both keys.  (A key at the value it has anyway changes nothing: a resolved
    configuration, as summary.json records it, reloads as it is.)"""
    def get(name):
        return getattr(numerics, name)

    preset = method_settings(numerics.method) if numerics.method in METHODS else {}
    fields = Numerics.__dataclass_fields__
    for key, acts, where in DEPENDENT:
        if key in given and get(key) != preset.get(key, fields[key].default) and not acts(get):
            raise SettingError(f"numerics.{key}", f"numerics.{key} acts only with {where}; remove it or "
                                                  f"change the setting it depends on")
