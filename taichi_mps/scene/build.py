"""From a validated :class:`~taichi_mps.scene.schema.Scene` to the built scene: particles,
solver parameters, the lattice and the solids' regions and shapes (Warp's
``ModelBuilder.finalize() -> Model``).

:func:`build` is the one entry: the run loop, the validation harnesses and the benchmark build
a scene once and hand the :class:`BuiltScene` to the simulation, probes, energy budget and
loads; nothing downstream re-reads geometry or recomputes the lattice.  Geometry errors (a
fluid block overlapping a wall or another block, particles outside the domain) are caught
here, before anything runs, as :class:`~taichi_mps.errors.SceneError`.
"""
import math
import os
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from . import geometry as builder
from ..errors import SceneError, SettingError
from .energy import obstacles
from .motions import build_motions
from .schema import Scene
from ..solver.params import SolverParams
from ..state import DUMMY, FLUID, WALL


@dataclass
class BuiltScene:
    """A scene built once: what everything downstream of ``scene/`` receives."""

    scene: Scene
    params: SolverParams
    x: np.ndarray          # (N, dim) positions
    kind: np.ndarray       # (N,) FLUID, WALL, DUMMY
    v: np.ndarray          # (N, dim) initial velocities
    owner: np.ndarray      # (N,) index of the [[wall]] entry of each particle, -1 for fluid
    origin: np.ndarray     # the lattice origin (mesh sites sit at origin + (k + 1/2) l0)
    regions: list          # leak-detection regions of the walls (:func:`solid_regions`)
    obstacles: list        # (lo, hi, inside(points)) of every box and mesh solid, in order
    # per mesh solid (wall index): (the lattice's volume of it: inside sites x l0^d, the mesh's)
    volumes: dict = None
    # the solids in prescribed motion: (wall index, particle ids, solver Motion) per [[motion]]
    motions: list = None
    # the sponge zones as the solver takes them (:class:`~taichi_mps.solver.sponge.Sponge`)
    sponges: list = None

    def moving(self):
        """(particle ids, Motion) of each moving solid, as the simulation takes them."""
        return [(ids, m) for _, ids, m in (self.motions or []) if m.apply == "walls"]

    def frame_motion(self):
        """The Motion whose frame the run is in (``apply = "frame"``), or None."""
        return next((m for _, _, m in (self.motions or []) if m.apply == "frame"), None)

    @property
    def n(self) -> int:
        return len(self.x)


def build(scene: Scene, warn: Optional[Callable[[str], None]] = None,
          check: Optional[Callable[[Scene, int, SolverParams], None]] = None) -> BuiltScene:
    """The built scene.  ``check(scene, particles, params)`` runs before any particle is made
    (the run loop's memory check, on the count of the boxes); ``warn(message)`` hears of
    geometry that is built but questionable."""
    params = solver_params(scene)
    if check is not None:
        check(scene, count_particles(scene), params)
    origin = lattice_origin(scene)
    regions = solid_regions(scene)
    x, kind, v, owner, shapes = _particles(scene, origin, warn, regions)
    volumes = {i: (s.lattice_volume, abs(s.signed_measure())) for i, s in shapes.items()}
    motions = build_motions(scene, x, owner)
    return BuiltScene(scene, params, x, kind, v, owner, origin, regions, obstacles(scene, shapes), volumes, motions,
                      sponge_zones(scene))


def sponge_zones(scene: Scene):
    """(lo, hi, axis, start, end, rate) of every [[sponge]]: the ramp runs from the entry face
    (the side waves come in by) to the far one."""
    out = []
    for z in scene.sponge:
        axis = "xyz".index(z.direction[1])
        start, end = (z.lo[axis], z.hi[axis]) if z.direction[0] == "+" else (z.hi[axis], z.lo[axis])
        out.append((list(z.lo), list(z.hi), axis, start, end, z.rate))
    return out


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
    """Fluid blocks must not overlap tank walls or each other (an obstacle inside a fluid
    block carves it instead); everything lies in the domain."""
    l0 = scene.particles.l0
    tol = 1e-9 * l0
    path = scene.source_path or scene.name
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)
    for i, f in enumerate(scene.fluid):
        if f.type == "mesh":
            continue  # checked on the particles (build_particles_owned)
        flo, fhi = np.array(f.lo), np.array(f.hi)
        for j, g in enumerate(scene.fluid[:i]):
            if g.type == "box" and _overlap(flo, fhi, np.array(g.lo), np.array(g.hi), tol):
                raise SceneError(f"{path}: fluid[{i}] overlaps fluid[{j}]")
        for j, w in enumerate(scene.wall):
            if w.type != "tank":
                continue  # an obstacle carves the fluid (build_particles_owned)
            olo, ohi, hlo, hhi = _solid_region(w, l0, dummy)
            if not _overlap(flo, fhi, olo, ohi, tol):
                continue
            clo, chi = np.maximum(flo, olo), np.minimum(fhi, ohi)
            if hlo is None or not _inside(clo, chi, hlo, hhi, tol):
                raise SceneError(f"{path}: fluid[{i}] (lo={f.lo}, hi={f.hi}) overlaps wall[{j}] "
                                 f"({w.type} lo={w.lo}, hi={w.hi} with its wall layers)")


def _inside_solid(pos, regions):
    for olo, ohi, hlo, hhi, _ in regions:
        if np.all(pos > olo) and np.all(pos < ohi) and not (
                hlo is not None and np.all(pos > hlo) and np.all(pos < hhi)):
            return True
    return False


def check_probes(scene: Scene, regions=None):
    """Every probe measures somewhere the fluid can be: inside the domain, and (a kernel
    pressure probe, a gauge line) not buried in a solid."""
    path = scene.source_path or scene.name
    lo, hi = np.array(scene.domain.lo), np.array(scene.domain.hi)
    regions = solid_regions(scene) if regions is None else regions
    for i, p in enumerate(scene.probe):
        key = f"probe[{i}] ({p.name})"
        if p.position is not None:
            pos = np.array(p.position)
            if np.any(pos < lo) or np.any(pos > hi):
                raise SceneError(f"{path}: {key}.position = {p.position} lies outside the domain "
                                 f"lo={scene.domain.lo}, hi={scene.domain.hi}")
            if p.kind == "pressure" and p.method == "kernel" and _inside_solid(pos, regions):
                raise SceneError(f"{path}: {key}.position = {p.position} lies inside a wall; a kernel "
                                 f"pressure probe averages fluid, so place it in the fluid (or use "
                                 f'method = "nearest_wall")')
        if p.kind == "pressure" and p.method == "nearest_wall" and not scene.wall:
            raise SceneError(f'{path}: {key}.method = "nearest_wall": the scene has no [[wall]] to read; '
                             f'use method = "kernel" (the fluid around the position)')
        if p.kind == "water_level" and p.x is not None:
            xs = np.array(p.x)
            if np.any(xs < lo[:-1]) or np.any(xs > hi[:-1]):
                raise SceneError(f"{path}: {key}.x = {p.x} lies outside the domain's horizontal extent "
                                 f"{scene.domain.lo[:-1]}..{scene.domain.hi[:-1]}")
        if p.kind == "front" and p.wall is not None and not lo[0] <= p.wall <= hi[0]:
            raise SceneError(f"{path}: {key}.wall = {p.wall} lies outside the domain along x "
                             f"({scene.domain.lo[0]}..{scene.domain.hi[0]})")


def _check_wall_overlap(path, walls, l0):
    """Two wall entries whose particles fall on the same lattice sites overlap."""
    keys, owner = [], []
    for i, (x, _) in enumerate(walls):
        keys.append(np.round(x / (0.5 * l0)).astype(np.int64))
        owner.append(np.full(len(x), i))
    if len(keys) < 2:
        return
    keys = np.concatenate(keys)
    owner = np.concatenate(owner)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    clash = owner != owner[first][inv]
    if clash.any():
        k = int(np.flatnonzero(clash)[0])
        a, b = int(owner[first][inv][k]), int(owner[k])
        raise SceneError(f"{path}: wall[{a}] and wall[{b}] overlap ({int(clash.sum())} particles of "
                         f"wall[{b}] sit on wall[{a}]'s, e.g. at {(keys[k] * 0.5 * l0).tolist()}); "
                         f"move or shrink one of them")


def build_particles(scene: Scene):
    """(x, kind, v) of every particle of the scene, checked against the domain."""
    x, kind, v, _ = build_particles_owned(scene)
    return x, kind, v


def lattice_origin(scene: Scene):
    """The scene lattice's origin: mesh solids and mesh fluids are sampled at origin + (k + 1/2) l0,
    the sites of the first fluid block when it is a box (so that an obstacle mesh standing in it
    carves whole sites), else of the origin."""
    f = scene.fluid[0]
    return np.array(f.lo, np.float64) if f.type == "box" else np.zeros(scene.particles.dim)


def _mesh_solid(scene, i, w, l0, dummy_layers, warn, origin):
    """(x, kind, shape) of a mesh wall: the inside sites closer to the surface than
    wall_layers + dummy_layers spacings; WALL within wall_layers l0 of it, DUMMY behind."""
    from .mesh import shape_of
    from .sampler import sample

    path = scene.source_path or scene.name
    where = f"{path}: wall[{i}]"
    shape = shape_of(w, scene.particles.dim, os.path.dirname(os.path.abspath(path)), where)
    _check_in_domain(scene, shape, where)
    reach = (w.wall_layers + dummy_layers) * l0
    x, dist, n_inside, shape.released = sample(shape, origin, l0, reach, skin_only=True, count=True,
                                               match_volume=True)
    # what the solid displaces on the lattice: its inside sites, which the fluid is carved of
    shape.lattice_volume = n_inside * l0 ** scene.particles.dim
    if not len(x):
        raise SceneError(f"{where}: the solid holds no lattice site at l0 = {l0} (it is thinner than one "
                         f"spacing); use a smaller l0 or a thicker solid")
    depth = float(dist.max())
    if depth < w.wall_layers * l0 and warn is not None:
        thick, need = 2.0 * depth + l0, 2 * w.wall_layers * l0
        a, b = _distinct(thick, need)
        warn(f"wall[{i}] is about {a} m thick, thinner than its {w.wall_layers} wall layers on both "
             f"faces need ({b} m at l0 = {l0}): every particle is WALL and the "
             f"faces share them; l0 <= {thick / (2 * w.wall_layers + 1):.3g} would resolve it")
    kind = np.where(dist < w.wall_layers * l0, WALL, DUMMY).astype(np.int32)
    return x, kind, shape


def _check_in_domain(scene, shape, where):
    """A surface reaching out of the domain would put particles outside it -- and a mesh in
    the wrong units (scale) would be sampled on a lattice of its own size: refused first."""
    lo, hi = np.array(scene.domain.lo), np.array(scene.domain.hi)
    tol = 0.5 * scene.particles.l0
    if np.any(shape.lo < lo - tol) or np.any(shape.hi > hi + tol):
        size = shape.hi - shape.lo
        raise SceneError(f"{where}: the surface spans {_pt(shape.lo)}..{_pt(shape.hi)} (size {_pt(size)}, after "
                         f"scale, rotate and translate), beyond the domain lo={scene.domain.lo}, "
                         f"hi={scene.domain.hi}; check scale (the file's units: a mesh in mm needs "
                         f"scale = 0.001) and translate, or enlarge [domain]")


def _pt(v):
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _distinct(a, b):
    """``a`` and ``b`` to 3 significant digits, or as many more as tell them apart."""
    for digits in range(3, 13):
        sa, sb = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if sa != sb:
            break
    return sa, sb


def _fluid_particles(scene, i, f, l0, origin):
    if f.type == "box":
        return builder.fluid_box(f.lo, f.hi, l0)
    from .mesh import shape_of
    from .sampler import sample

    path = scene.source_path or scene.name
    shape = shape_of(f, scene.particles.dim, os.path.dirname(os.path.abspath(path)), f"{path}: fluid[{i}]")
    _check_in_domain(scene, shape, f"{path}: fluid[{i}]")
    x, _ = sample(shape, origin, l0, l0)
    return x, np.full(len(x), FLUID, np.int32)


def _near_solid(x, solid_x, dist):
    """Mask of the points ``x`` closer than ``dist`` to any of ``solid_x`` (cell hash of side
    ``dist``; solid particles lie at least ``dist`` apart on their lattice, one per cell)."""
    if not len(x) or not len(solid_x):
        return np.zeros(len(x), bool)
    lo = np.minimum(x.min(0), solid_x.min(0)) - 2 * dist
    span = np.floor((np.maximum(x.max(0), solid_x.max(0)) + 2 * dist - lo) / dist).astype(np.int64) + 1

    def key(c):
        return np.ravel_multi_index(tuple(c.T), tuple(span))

    skeys, first = np.unique(key(np.floor((solid_x - lo) / dist).astype(np.int64)), return_index=True)
    cx = np.floor((x - lo) / dist).astype(np.int64)
    near = np.zeros(len(x), bool)
    d = x.shape[1]
    for off in np.stack(np.meshgrid(*[[-1, 0, 1]] * d, indexing="ij"), -1).reshape(-1, d):
        k = key(cx + off)
        pos = np.minimum(np.searchsorted(skeys, k), len(skeys) - 1)
        hit = skeys[pos] == k
        j = first[pos]
        near |= hit & (((x - solid_x[j]) ** 2).sum(1) < dist * dist)
    return near


def build_particles_owned(scene: Scene, warn=None):
    """(x, kind, v, owner): :func:`build_particles` and, per particle, the index of the
    ``[[wall]]`` entry it belongs to (-1 for fluid).  ``warn(message)`` hears of geometry
    that is built but questionable (a solid thinner than its wall layers)."""
    return _particles(scene, lattice_origin(scene), warn)[:4]


def _particles(scene: Scene, origin, warn, regions=None):
    """(x, kind, v, owner, {wall index: shape} of the mesh solids); ``regions``: the walls'
    leak regions, when already computed."""
    check_geometry(scene)
    check_probes(scene, regions)
    l0 = scene.particles.l0
    d = scene.particles.dim
    dummy_default = builder.default_dummy_layers(scene.numerics.re_nd)
    path = scene.source_path or scene.name
    walls, shapes = [], {}
    for i, w in enumerate(scene.wall):
        dummy = w.dummy_layers or dummy_default
        if w.type == "tank":
            x, k = builder.tank(w.lo, w.hi, l0, w.wall_layers, dummy, w.open_top)
        elif w.type == "box":
            x, k = builder.solid_box(w.lo, w.hi, l0, w.wall_layers, dummy, origin)
        else:
            x, k, shapes[i] = _mesh_solid(scene, i, w, l0, dummy, warn, origin)
        walls.append((x, k))
    _check_wall_overlap(path, walls, l0)
    solid_x = np.concatenate([x for x, _ in walls]) if walls else np.zeros((0, d))
    obstacles = [(np.array(w.lo), np.array(w.hi)) for w in scene.wall if w.type == "box"]
    fluids, vels = [], []
    for i, f in enumerate(scene.fluid):
        x, k = _fluid_particles(scene, i, f, l0, origin)
        if len(x) and (obstacles or shapes):
            tol = 1e-9 * l0
            carved = np.zeros(len(x), bool)
            for blo, bhi in obstacles:
                carved |= np.all((x > blo - tol) & (x < bhi + tol), axis=1)
            for shape in shapes.values():
                # inside the surface, but for the sites the volume match released
                carved |= shape.inside(x, l0) & ~_near_solid(x, shape.released, 0.5 * l0)
            # a fluid site off the solids' lattice may sit next to a wall particle
            carved |= _near_solid(x, solid_x, 0.5 * l0)
            if carved.all():
                raise SceneError(f"{path}: fluid[{i}] lies entirely inside the solids: no fluid particle is left")
            x, k = x[~carved], k[~carved]
        if f.type == "mesh" and not len(x):
            raise SceneError(f"{path}: fluid[{i}]: the closed surface holds no lattice site at l0 = {l0}")
        fluids.append((x, k))
        vels.append(np.tile(np.array(f.velocity or [0.0] * d), (len(x), 1)))
    _check_fluid_overlap(path, fluids, l0)
    if scene.particles.jitter > 0.0:
        fluids = _jittered(fluids, scene.particles.jitter * l0, scene.particles.seed)
    parts = fluids + walls
    vels += [np.zeros((len(x), d)) for x, _ in walls]
    labels = [f"fluid[{i}]" for i in range(len(fluids))] + [f"wall[{i}]" for i in range(len(walls))]
    lo, hi = np.array(scene.domain.lo), np.array(scene.domain.hi)
    for (x, _), label in zip(parts, labels):
        out = np.any((x < lo) | (x >= hi), axis=1)
        if out.any():
            raise SceneError(f"{path}: {label} has {int(out.sum())} particles outside the domain "
                             f"lo={scene.domain.lo}, hi={scene.domain.hi} (e.g. at {x[out][0].tolist()})")
    x, kind = builder.combine(*parts)
    v = np.concatenate(vels)
    owner = np.concatenate([np.full(len(px), -1 if j < len(fluids) else j - len(fluids), np.int64)
                            for j, (px, _) in enumerate(parts)])
    if not (kind == FLUID).any():
        raise SceneError(f"{path}: the fluid blocks hold no particle at l0 = {l0}")
    return x, kind, v, owner, shapes


def _jittered(fluids, amplitude, seed):
    """Every fluid particle displaced by a uniform draw in [-amplitude, amplitude] per axis
    (one generator over the fluid entries in order, so a seed gives one arrangement)."""
    rng = np.random.default_rng(seed)
    return [(x + rng.uniform(-amplitude, amplitude, x.shape), k) for x, k in fluids]


def _check_fluid_overlap(path, fluids, l0):
    """Two fluid entries (one of them a mesh: boxes are checked by their corners) that put
    particles on the same sites overlap."""
    for i in range(1, len(fluids)):
        prior = np.concatenate([f[0] for f in fluids[:i]])
        clash = _near_solid(fluids[i][0], prior, 0.5 * l0)
        if clash.any():
            raise SceneError(f"{path}: fluid[{i}] overlaps an earlier fluid entry ({int(clash.sum())} "
                             f"particles, e.g. at {fluids[i][0][clash][0].tolist()})")


def solid_regions(scene: Scene):
    """Leak-detection regions (outer_lo, outer_hi, hollow_lo, hollow_hi, frame) of every wall
    item, as built; ``frame``: the index of the [[motion]] that moves it (its region moves with
    it, :class:`~taichi_mps.solver.health.HealthCheck`), -1 for a fixed wall.

    A fluid particle counts as having crossed a wall only once it is more than one l0 inside
    the solid, past the first wall layer: an impact presses healthy fluid a fraction of l0
    beyond the wall's face (measured: up to 1 mm at l0 = 5 cm on the SPHERIC obstacle)."""
    l0 = scene.particles.l0
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)
    frame = {m.solid: k for k, m in enumerate(x for x in scene.motion if x.apply == "walls")}
    out = []
    for w in scene.wall:
        if w.type == "mesh":
            continue  # no box to test against: leaks through a mesh wall are not detected
        olo, ohi, hlo, hhi = _solid_region(w, l0, dummy)
        f = frame.get(w.name, -1) if w.name else -1
        if hlo is None:  # solid box: shrink it
            out.append((olo + l0, ohi - l0, None, None, f))
        else:            # tank: grow the hollow
            out.append((olo, ohi, hlo - l0, hhi + l0, f))
    return out


# particle and cell indices are 32-bit on the device
MAX_INDEX = 2**31 - 1


def _box_cells(lo, hi, l0):
    """Lattice sites per axis of a box, as floats (no overflow, whatever the numbers)."""
    return [float(math.floor((b - a) / l0 + 1e-6)) for a, b in zip(lo, hi)]


def count_particles(scene: Scene) -> int:
    """Particles the scene will have, from the boxes alone (nothing is built; mesh entries
    are left out, they are sampled later); raises
    :class:`SceneError` for a count past what the device indices can address."""
    l0 = scene.particles.l0
    dummy = builder.default_dummy_layers(scene.numerics.re_nd)
    path = scene.source_path or scene.name
    total = 0.0
    for f in scene.fluid:
        if f.type == "box":
            total += math.prod(_box_cells(f.lo, f.hi, l0))
    for w in scene.wall:
        if w.type == "mesh":
            continue  # counted when sampled (the surface is not read here)
        inner = _box_cells(w.lo, w.hi, l0)
        if w.type == "box":
            layers = w.wall_layers + (w.dummy_layers or dummy)
            total += math.prod(inner) - math.prod(max(0.0, c - 2 * layers) for c in inner)
            continue
        layers = w.wall_layers + (w.dummy_layers or dummy)
        outer = [c + 2 * layers for c in inner]
        if w.open_top:
            outer[-1] = inner[-1] + layers
        total += math.prod(outer) - math.prod(inner)
    if total > MAX_INDEX:
        raise SceneError(f"{path}: particles.l0 = {l0:g} gives about {total:.3g} particles, more than "
                         f"{MAX_INDEX:,} (the most a run can index); use a larger l0 or smaller boxes")
    return int(round(total))


def grid_shape(scene: Scene, params: SolverParams):
    """Cells of the neighbour grid over the domain along each axis (its side is the list
    radius); raises :class:`SceneError` when the domain needs more than the device indices
    address."""
    side = params.re_max + params.skin
    lo, hi = scene.domain.lo, scene.domain.hi
    shape = tuple(max(1, math.ceil((b - a) / side)) for a, b in zip(lo, hi))
    cells = math.prod(float(n) for n in shape)
    if cells > MAX_INDEX:
        raise SceneError(f"{scene.source_path or scene.name}: the domain lo={lo}, hi={hi} needs about "
                         f"{cells:.3g} neighbour-grid cells of {side:.3g} m, more than {MAX_INDEX:,}; "
                         f"shrink [domain] to the region the fluid can reach")
    return shape


