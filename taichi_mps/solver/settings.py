"""Every solver setting, declared once: the ``[physics]``, ``[numerics]`` and ``[health]``
sections of a scene file.

Each field carries its type, default, range or choices and documentation (see
:func:`taichi_mps.options.spec`).  From these declarations come: the scene checks (with the
key path in every message), :class:`~taichi_mps.solver.params.SolverParams` (built
mechanically, field by field), its checks for Python callers, and the settings tables of
``scenes/README.md``.  Adding a ``[numerics]`` setting is one field here plus its use.

Cross-field rules live in :func:`check_rules`; they raise
:class:`~taichi_mps.errors.SettingError` naming the key.
"""
from dataclasses import dataclass
from typing import List, Optional

from ..errors import SettingError
from ..options import spec

SOURCES = ("pnd", "divergence", "mixed", "hs", "ecs")
GRADIENTS = ("standard", "corrected")
PRESSURE_GRADIENTS = ("standard", "corrected", "symmetric", "adjoint")
PRECONDITIONERS = ("auto", "jacobi", "ssor", "twolevel")
POLICIES = ("stop", "warn")
COLLISION_MODELS = ("koshizuka", "dynamic")
WALL_COLLISIONS = ("pair", "normal")


@dataclass
class Physics:
    rho: float = spec(1000.0, kind=float, lo=0.0, lo_open=True, units="kg/m^3", doc="density")
    nu: float = spec(1.0e-6, kind=float, lo=0.0, units="m^2/s", doc="kinematic viscosity")
    gravity: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m/s^2",
                                          doc="gravity; default -9.81 on the last axis")


@dataclass
class Numerics:
    dt: float = spec(1.0e-3, kind=float, lo=0.0, lo_open=True, units="s",
                     doc="time step, or its maximum with courant > 0")
    courant: float = spec(0.0, kind=float, lo=0.0, hi=1.0,
                          doc="adaptive time step: dt <= C l0 / max|u| and C sqrt(l0/|g|); 0: fixed dt")
    viscous_number: float = spec(0.125, kind=float, lo=0.0, lo_open=True, hi=1.0,
                                 doc="adaptive time step: dt <= this x l0^2 / nu")
    re_nd: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_nd_ratio",
                        doc="radius of the number density, in l0")
    re_grad: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_grad_ratio",
                          doc="radius of the gradient and divergence, in l0")
    re_lap: float = spec(3.1, kind=float, lo=1.0, lo_open=True, hi=6.0, param="re_lap_ratio",
                         doc="radius of the Laplacian, in l0")
    beta: float = spec(0.97, kind=float, lo=0.0, lo_open=True, hi=1.0,
                       doc="free surface where n* < beta n0 (Dirichlet p = 0)")
    surface_count_ratio: float = spec(0.0, kind=float, lo=0.0, hi=1.0,
                                      doc="also free surface below this fraction of the lattice's "
                                          "neighbour count; 0: off")
    surface_eigen: float = spec(0.0, kind=float, lo=0.0, hi=1.0,
                                doc="also free surface where the smallest eigenvalue of d C_i / n_i (C_i the "
                                    "moment matrix over every neighbour within re_nd) is below this: a "
                                    "one-sided neighbourhood however compressed (Marrone et al. 2010's "
                                    "criterion without the scan cone; 1 inside, 0.74 on a flat 2D surface "
                                    "of the lattice); 0: off")
    surface_cone: bool = spec(True, kind=bool,
                              doc="the scan cone of Marrone et al. (2010): a particle that the criteria "
                                  "above mark as free surface stays so only if no neighbour lies in the "
                                  "cone along its normal (or its smallest eigenvalue of d C_i / n_i is "
                                  "below 0.2), so that an interior particle beside a void or a wall is "
                                  "not made Dirichlet (mps/operators.py: scan_cone; on by default, "
                                  "README: Validation)")
    spray_surface: bool = spec(False, kind=bool,
                               doc="a fluid particle with no fluid neighbour within re_nd (a lone spray "
                                   "particle) is free surface whatever its wall and dummy neighbours: a "
                                   "droplet carries no pressure, and the wall collision, not the PPE, "
                                   "stops it at a wall (off by default: measured only with the candidate X, "
                                   "README: Validation, \"Spray at a wall, and X\")")
    source: str = spec("mixed", kind=str, choices=SOURCES,
                       doc="PPE source: pnd (eq. 21), divergence (eq. 22), mixed (divergence + "
                           "gamma x pnd, Tanaka & Masunaga 2010; the default, README: Validation), hs "
                           "(Khayyer & Gotoh 2009: the exact rate of n), ecs (hs + the error-"
                           "compensating terms of Khayyer & Gotoh 2011)")
    source_gradient: str = spec("corrected", kind=str, choices=GRADIENTS,
                                doc="gradient in the source's divergence: standard (eq. 1) or corrected (eq. 17)")
    pressure_gradient: str = spec("corrected", kind=str, choices=PRESSURE_GRADIENTS,
                                  doc="pressure force: standard (eq. 1) or corrected (eq. 17), both on p - "
                                      "p-hat_i; symmetric: the antisymmetric CMPS pair form (Khayyer & Gotoh "
                                      "2008), momentum-conserving; adjoint: minus the adjoint of the source's "
                                      "divergence (energy-consistent with it, momentum-conserving)")
    gamma: Optional[float] = spec(None, kind=float, lo=0.0, hi=1.0, optional=True,
                                  doc="relaxation of the pnd term; default 0.2 (pnd) / 0.05 (mixed)")
    compressibility: float = spec(0.0, kind=float, lo=0.0, hi=1.0,
                                  doc="alpha of the PPE diagonal term alpha rho/dt^2 p")
    clamp_negative: bool = spec(True, kind=bool, doc="clamp negative pressure to 0 after the solve")
    cg_tol: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, hi=1.0, optional=True,
                                   doc="relative residual of the pressure solve; default 1e-9 (f64) / 1e-5 (f32, whose true residual bottoms out near 5e-6)")
    cg_max_iter: int = spec(2000, kind=int, lo=1, hi=10**7, doc="iterations per pressure solve")
    guard: float = spec(0.99, kind=float, lo=0.0, hi=1.0,
                        doc="det C / (tr C/d)^d below which the corrected gradient (eq. 17; source "
                            "divergence, unless source_guard is set, and pressure force) falls back to "
                            "the standard one (eq. 1). "
                            "The default keeps the correction to nearly isotropic neighbourhoods: in "
                            "one-sided ones (free surface, surge front) the corrected force creates "
                            "energy (dam break: +2.8% of the releasable energy at 1e-3, +1.6% at 0.9, "
                            "+0.11% at 0.99; with the default's shifting and walls at 0.5 l0: +1.15% "
                            "at 0.9, +0.79% at 0.95 (+1.06% at half the spacing), README: "
                            "Validation)")
    source_guard: Optional[float] = spec(None, kind=float, lo=0.0, hi=1.0, optional=True,
                                         doc="the guard of the source's corrected divergence alone (eq. 22 "
                                             "with eq. 17); default: guard, as before the setting existed. The "
                                             "energy the correction creates in one-sided neighbourhoods is the "
                                             "pressure force's: with walls at 0.5 l0, 0.9 here keeps "
                                             "dam_break_2d's energy at or below E0 where guard 0.9 raises it by "
                                             "1.15% (README: Validation)")
    surface_support: float = spec(1.0, kind=float, lo=1.0, hi=2.0,
                                  doc="cap of the factor alpha_i = 1/lambda_min(d C_i/n0) that scales the "
                                      "standard pressure force on a free-surface particle (where the guard "
                                      "rejects C_i), so that its missing neighbours' support is restored: a "
                                      "flat surface's top particle otherwise gets half the gradient below it "
                                      "and the column's pressure rises by ~rho g l0/2 (2D still tank: +1.4%); "
                                      "2 is a flat surface's exact value; 1, the default, turns it off (at 2 "
                                      "the 2D tank's mean is within 1% but the 3D tank's is not, and at "
                                      "Lobovsky's 5 mm two of four realisations break the speed limit, "
                                      "README: Validation).  Standard and corrected "
                                      "forces; the symmetric and adjoint ones ignore it "
                                      "(mps/operators.py: support_factor)")
    pair_weights: bool = spec(True, kind=bool,
                              doc="store PPE weights per pair: ~5x faster CG in 3D, ~2.4 KB/particle")
    skin: float = spec(0.3, kind=float, lo=0.0, hi=2.0, param="skin_ratio",
                       doc="Verlet skin of the neighbour list in l0: rebuilt once a particle has moved "
                           "skin/2 (0: twice every step); results equal a fresh search's up to round-off")
    preconditioner: str = spec("auto", kind=str, choices=PRECONDITIONERS,
                               doc="CG preconditioner. twolevel (needs pair_weights): Jacobi + a coarse "
                                   "correction on the grid cells, ~25 iterations at any size, serial coarse "
                                   "solve; ssor (needs pair_weights): 2-4x fewer 2D iterations at ~2x the cost "
                                   "each; auto: twolevel on the CPU with pair_weights from 3,000 fluid + wall "
                                   "particles (below, Jacobi's few iterations are cheaper), else jacobi")
    ssor_omega: float = spec(1.7, kind=float, lo=0.0, lo_open=True, hi=2.0, hi_open=True,
                             doc="SSOR relaxation factor")
    shifting: bool = spec(True, kind=bool,
                          doc="particle shifting after the correction: Lind et al. (2012) with the "
                              "OPS free-surface treatment (Khayyer et al. 2017), velocity re-interpolated "
                              "(solver/shifting.py)")
    shifting_coefficient: float = spec(0.5, kind=float, lo=0.0, lo_open=True, hi=20.0,
                                       doc="A of the shift dr = -A l0 |u| dt grad C (Lind's D = A h |u| dt; "
                                           "Lind's A = 2 blew the default up in dam_break_2d at 0.23 s)")
    shifting_max: float = spec(0.2, kind=float, lo=0.0, lo_open=True, hi=1.0,
                               doc="largest shift per step, in l0")
    collision: bool = spec(True, kind=bool,
                           doc="the collision model of collision_model (without one a spray particle landing "
                               "on a wall can penetrate it and blow the step up)")
    collision_ratio: float = spec(0.8, kind=float, lo=0.0, lo_open=True, hi=1.0,
                                  doc="collision distance of the koshizuka model, in l0 (at 0.5 the "
                                      "default method blows up where the reflected wave plunges in "
                                      "dam_break_2d; 0.7 and 0.8 complete it, 0.8 is the default)")
    restitution: float = spec(0.2, kind=float, lo=0.0, hi=1.0, doc="collision restitution coefficient")
    collision_model: str = spec("dynamic", kind=str, choices=COLLISION_MODELS,
                                doc="koshizuka: pairs closer than collision_ratio l0 collide, before the "
                                    "pressure solve; dynamic: fluid pairs below l0 collide by Jandaghian & "
                                    "Shakibaeinia's (2020) dynamic particle collision (coefficient "
                                    "sqrt(l0/r - 1), 1 below l0/2, plus a pressure-based repulsion of "
                                    "separating pairs) after the correction, walls keep the koshizuka "
                                    "model (solver/collision.py)")
    wall_collision: str = spec("pair", kind=str, choices=WALL_COLLISIONS,
                               doc="how a fluid particle closer than collision_ratio l0 to a wall or dummy "
                                   "particle collides: pair: along each such pair (Koshizuka's model; a "
                                   "particle sliding along the wall lattice meets the pair directions of "
                                   "the wall particles ahead, a friction); normal: once, along the wall's "
                                   "normal estimated from the wall and dummy neighbours, tangential "
                                   "velocity untouched (solver/step.py; measured: SPHERIC test 2's H1 worse, "
                                   "0.106 against 0.041 m RMS to 2.8 s, README: Validation)")
    collision_repulsion: float = spec(0.0, kind=float, lo=0.0, hi=1.0,
                                      doc="lambda of the dynamic model's repulsion pressure chi max(min(lambda "
                                          "|p_i + p_j|, lambda p_max), p_min); 0: collision only (the default: "
                                          "the paper's 0.2 raised the energy by 5.4% in lobovsky_2014 at 5 mm "
                                          "and the 2D still-water std to 3.2%, README: Validation)")
    collision_p_min: float = spec(0.0, kind=float, lo=0.0, units="Pa",
                                  doc="p_min of the dynamic model's repulsion pressure (acts on pairs "
                                      "below l0 at any pressure)")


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
