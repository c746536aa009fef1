"""From a validated :class:`~taichi_mps.scene.schema.Scene` to particles and solver parameters.

Geometry errors (a fluid block overlapping a wall or another block, particles outside the
domain) are caught here, before anything runs, as :class:`~taichi_mps.errors.SceneError`.
"""
import numpy as np

from . import geometry as builder
from ..errors import SceneError, SettingError
from .schema import Scene
from ..solver.params import SolverParams
from ..state import FLUID


def solver_params(scene: Scene) -> SolverParams:
    """The solver parameters of a scene, field by field from its declared sections."""
    try:
        return SolverParams.from_sections(scene.particles.dim, scene.particles.l0, scene.physics,
                                          scene.numerics)
    except SettingError as exc:
        raise SceneError(f"{scene.source_path or scene.name}: {exc}") from None


def _solid_region(w, l0, dummy_default):
    """(outer_lo, outer_hi, hollow_lo, hollow_hi) of a wall item: the solid is outer - hollow."""
    lo = np.array(w.lo)
    hi = np.array(w.hi)
    if w.type == "box":
        return lo, hi, None, None
    layers = w.wall_layers + (w.dummy_layers or dummy_default)
    olo, ohi = lo - layers * l0, hi + layers * l0
    hlo, hhi = lo.copy(), hi.copy()
    if w.open_top:
        ohi[-1] = hi[-1]
        hhi[-1] = np.inf
    return olo, ohi, hlo, hhi


def _overlap(alo, ahi, blo, bhi, tol):
    return bool(np.all(np.minimum(ahi, bhi) - np.maximum(alo, blo) > tol))


def _inside(alo, ahi, blo, bhi, tol):
    return bool(np.all(alo >= blo - tol) and np.all(ahi <= bhi + tol))


def check_geometry(scene: Scene):
    """Fluid blocks must not overlap walls or each other; everything lies in the domain."""
    l0 = scene.particles.l0
    tol = 1e-9 * l0
    path = scene.source_path or scene.name
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)
    for i, f in enumerate(scene.fluid):
        flo, fhi = np.array(f.lo), np.array(f.hi)
        for j, g in enumerate(scene.fluid[:i]):
            if _overlap(flo, fhi, np.array(g.lo), np.array(g.hi), tol):
                raise SceneError(f"{path}: fluid[{i}] overlaps fluid[{j}]")
        for j, w in enumerate(scene.wall):
            olo, ohi, hlo, hhi = _solid_region(w, l0, dummy)
            if not _overlap(flo, fhi, olo, ohi, tol):
                continue
            clo, chi = np.maximum(flo, olo), np.minimum(fhi, ohi)
            if hlo is None or not _inside(clo, chi, hlo, hhi, tol):
                raise SceneError(f"{path}: fluid[{i}] (lo={f.lo}, hi={f.hi}) overlaps wall[{j}] "
                                 f"({w.type} lo={w.lo}, hi={w.hi} with its wall layers)")


def build_particles(scene: Scene):
    """(x, kind, v) of every particle of the scene, checked against the domain."""
    check_geometry(scene)
    l0 = scene.particles.l0
    d = scene.particles.dim
    dummy_default = builder.default_dummy_layers(scene.numerics.re_nd)
    parts, vels, labels = [], [], []
    for i, f in enumerate(scene.fluid):
        x, k = builder.fluid_box(f.lo, f.hi, l0)
        parts.append((x, k))
        vels.append(np.tile(np.array(f.velocity or [0.0] * d), (len(x), 1)))
        labels.append(f"fluid[{i}]")
    for i, w in enumerate(scene.wall):
        if w.type == "tank":
            x, k = builder.tank(w.lo, w.hi, l0, w.wall_layers, w.dummy_layers or dummy_default, w.open_top)
        else:
            x, k = builder.solid_box(w.lo, w.hi, l0, w.wall_layers)
        parts.append((x, k))
        vels.append(np.zeros((len(x), d)))
        labels.append(f"wall[{i}]")
    path = scene.source_path or scene.name
    lo, hi = np.array(scene.domain.lo), np.array(scene.domain.hi)
    for (x, _), label in zip(parts, labels):
        out = np.any((x < lo) | (x >= hi), axis=1)
        if out.any():
            raise SceneError(f"{path}: {label} has {int(out.sum())} particles outside the domain "
                             f"lo={scene.domain.lo}, hi={scene.domain.hi} (e.g. at {x[out][0].tolist()})")
    x, kind = builder.combine(*parts)
    v = np.concatenate(vels)
    if not (kind == FLUID).any():
        raise SceneError(f"{path}: the fluid blocks hold no particle at l0 = {l0}")
    return x, kind, v


def solid_regions(scene: Scene):
    """Leak-detection regions (outer_lo, outer_hi, hollow_lo, hollow_hi) of every wall item.

    A fluid particle counts as having crossed a wall only once it is more than one l0 inside
    the solid, past the first wall layer: an impact presses healthy fluid a fraction of l0
    beyond the wall's face (measured: up to 1 mm at l0 = 5 cm on the SPHERIC obstacle)."""
    l0 = scene.particles.l0
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)
    out = []
    for w in scene.wall:
        olo, ohi, hlo, hhi = _solid_region(w, l0, dummy)
        if hlo is None:  # solid box: shrink it
            out.append((olo + l0, ohi - l0, None, None))
        else:            # tank: grow the hollow
            out.append((olo, ohi, hlo - l0, hhi + l0))
    return out


def count_particles(scene: Scene) -> int:
    """Particles the scene will have, from the boxes alone (nothing is built)."""
    l0 = scene.particles.l0
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)

    def cells(lo, hi):
        return np.floor((np.asarray(hi) - np.asarray(lo)) / l0 + 1e-6).astype(np.int64)

    total = 0
    for f in scene.fluid:
        total += int(np.prod(cells(f.lo, f.hi)))
    for w in scene.wall:
        inner = cells(w.lo, w.hi)
        if w.type == "box":
            total += int(np.prod(inner))
            continue
        layers = w.wall_layers + (w.dummy_layers or dummy)
        outer = inner + 2 * layers
        if w.open_top:
            outer[-1] = inner[-1] + layers
        total += int(np.prod(outer) - np.prod(inner))
    return total


def estimate_bytes(n_particles: int, dim: int, pair_weights: bool, precision: str) -> int:
    """Device memory a simulation of n particles needs (measured per-particle sizes of
    BENCHMARKS.md, f64; halved reals for f32), with a 20% margin."""
    per = {(2, True): 830, (2, False): 600, (3, True): 2370, (3, False): 910}[(dim, bool(pair_weights))]
    if precision == "f32":
        per = int(per * 0.6)
    return int(1.2 * per * n_particles)
