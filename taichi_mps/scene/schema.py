"""Typed, validated scene configuration from TOML.

A scene file is parsed with ``tomllib`` and checked against the dataclasses below.  Each
field declares its type and allowed range or choices (``spec``); every error names the
file, the key path and what is allowed, and unknown keys get a did-you-mean::

    scenes/x.toml: numerics.source = "divergance": expected one of pnd, divergence, mixed

Overrides (``--set numerics.source=pnd``) are applied to the raw TOML before validation,
so they are checked exactly like the file.  The [physics], [numerics] and [health] sections are declared with the solver
(:mod:`taichi_mps.solver.settings`), the rest here; ``scenes/README.md``'s tables are
generated from these declarations (:mod:`taichi_mps.scene.docs`).
"""
from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

from .. import options
from ..errors import SceneError, SettingError
from ..io.probes_csv import RESERVED
from ..options import spec
from ..render.colors import FIELDS as COLOR_FIELDS
from ..solver.settings import Health, Numerics, Physics, check_given, check_rules, with_method
from .mesh import AXES
from .probes import DEPTH_SUPPORT, PRESSURE_METHODS, PROBE_KINDS, WATER_LEVELS

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib


# ---- sections -------------------------------------------------------------------------------
@dataclass
class Particles:
    dim: int = spec(kind=int, choices=(2, 3), doc="dimension")
    l0: float = spec(kind=float, lo=0.0, lo_open=True, units="m", doc="particle spacing")
    jitter: float = spec(0.0, kind=float, lo=0.0, hi=0.01,
                         doc="fluid particles displaced from their lattice sites by up to this fraction of l0 "
                             "per axis (uniform, from seed): a realisation of the same flow, for the spread "
                             "of chaotic metrics such as an impact time; 0: the lattice")
    seed: int = spec(0, kind=int, lo=0, hi=2 ** 32 - 1, doc="random seed of jitter")


# The keys of a closed surface ([[wall]] and [[fluid]] of type "mesh"), declared once here.
def _mesh_file():
    return spec(None, kind=str, optional=True,
                doc='mesh: an .stl, .obj or .ply file (watertight), or in 2D a two-column x, y .csv '
                    'polygon; relative to the scene file')


def _mesh_vertices():
    return spec(None, kind="points", optional=True, units="m",
                doc="mesh, 2D: a closed polygon [[x, y], ...] (instead of file)")


def _mesh_scale():
    return spec(1.0, kind=float, lo=0.0, lo_open=True, doc="mesh: scale factor, applied first (e.g. 0.001 for mm)")


def _mesh_rotate():
    return spec(None, kind=list, optional=True,
                doc="mesh: degrees about x, then y, then z ([rx, ry, rz]; a 2D polygon: [rz]), after scale")


def _mesh_translate():
    return spec(None, kind="vector", optional=True, units="m", doc="mesh: shift, applied last")


def _mesh_section_axis():
    return spec(None, kind=str, choices=AXES, optional=True,
                doc="mesh file in a 2D scene: the axis normal to the cutting plane; the other two "
                    "axes, in order, become x and y")


def _mesh_section_at():
    return spec(0.0, kind=float, units="m", doc="mesh file in a 2D scene: where the plane cuts that axis")


MESH_KEYS = ("file", "vertices", "scale", "rotate", "translate", "section_axis", "section_at")


@dataclass
class Fluid:
    type: str = spec("box", kind=str, choices=("box", "mesh"),
                     doc="box: the block lo..hi; mesh: the inside of a closed surface (file or vertices)")
    lo: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                     doc="box: lower corner of the fluid block")
    hi: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m", doc="box: upper corner")
    velocity: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m/s",
                                           doc="initial velocity; default at rest")
    file: Optional[str] = _mesh_file()
    vertices: Optional[List[List[float]]] = _mesh_vertices()
    scale: float = _mesh_scale()
    rotate: Optional[List[float]] = _mesh_rotate()
    translate: Optional[List[float]] = _mesh_translate()
    section_axis: Optional[str] = _mesh_section_axis()
    section_at: float = _mesh_section_at()


@dataclass
class Wall:
    type: str = spec(kind=str, choices=("tank", "box", "mesh"),
                     doc="tank: walls around the inner box lo..hi; box: a solid block; mesh: the solid "
                         "inside a closed surface (an obstacle, or a container's walls), its skin sampled "
                         "on the scene lattice")
    lo: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                     doc="tank, box: lower corner (tank: of the inside)")
    hi: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m", doc="tank, box: upper corner")
    file: Optional[str] = _mesh_file()
    vertices: Optional[List[List[float]]] = _mesh_vertices()
    scale: float = _mesh_scale()
    rotate: Optional[List[float]] = _mesh_rotate()
    translate: Optional[List[float]] = _mesh_translate()
    section_axis: Optional[str] = _mesh_section_axis()
    section_at: float = _mesh_section_at()
    open_top: bool = spec(True, kind=bool, doc="tank only: no lid")
    wall_layers: int = spec(2, kind=int, lo=1, hi=8, doc="layers of WALL particles (pressure unknowns)")
    dummy_layers: Optional[int] = spec(None, kind=int, lo=1, hi=8, optional=True,
                                       doc="layers of DUMMY particles behind them; default ceil(re_nd) - 1")
    name: str = spec("", kind=str, doc="a named solid's pressure force and moment go to forces.csv "
                                       "(one row per output interval); empty: not reported")
    moment_about: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                               doc="named solid: the point its moment is taken about; "
                                                   "default the origin")


MOTION_TYPES = ("sine", "table", "piston", "flap")


@dataclass
class Motion:
    solid: str = spec(kind=str, doc="the [[wall]] (by its name) that moves; it moves rigidly, its particles "
                                    "carrying its velocity")
    type: str = spec(kind=str, choices=MOTION_TYPES,
                     doc="sine: d = r(t) a sin(2 pi t / T + phase), the angle likewise; table: a CSV of "
                         "t, displacement (one column per axis) and optionally an angle, interpolated by "
                         "monotone cubic Hermite (Fritsch & Carlson 1980); piston, flap: wave makers "
                         "making waves along +x of wave_height and period by Biesel's transfer function")
    amplitude: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                            doc="sine: displacement amplitude per axis; default none")
    rotation_amplitude: float = spec(0.0, kind=float, lo=-90.0, hi=90.0, units="deg",
                                     doc="sine: angle amplitude about pivot (and axis in 3D)")
    period: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, optional=True, units="s",
                                   doc="sine, piston, flap: the period T")
    wave_height: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, optional=True, units="m",
                                        doc="piston, flap: the target height H of the progressive wave")
    depth: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, optional=True, units="m",
                                  doc="piston, flap: the still-water depth at the paddle (Biesel's h)")
    phase: float = spec(0.0, kind=float, units="deg", doc="sine: phase at t = 0")
    ramp: float = spec(0.0, kind=float, lo=0.0, units="s",
                       doc="sine, piston, flap: the amplitude grows from 0 over this time, r(t) = (1 - cos(pi t / ramp)) / 2; "
                           "0: none (the solid starts at its t = 0 pose with its velocity then)")
    file: Optional[str] = spec(None, kind=str, optional=True,
                               doc="table: CSV rows t, dx, dy(, dz)(, angle in deg), t increasing from <= 0 "
                                   "past run.end_time; relative to the scene file")
    pivot: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                        doc="the point rotations are about, where the solid was built (flap: "
                                            "the hinge, on the bed); default the centre of the solid's "
                                            "particles' bounding box")
    axis: Optional[List[float]] = spec(None, kind="vector3", optional=True,
                                       doc="3D: the rotation axis (needed with a rotation; flap: default [0, 1, 0])")
    apply: str = spec("walls", kind=str, choices=("walls", "frame"),
                      doc="walls: the solid moves; frame: it stays and the run is in its frame, the fluid "
                          "feeling the motion's inertial forces (the tank-fixed view; the only motion)")


SPONGE_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass
class Sponge:
    lo: List[float] = spec(kind="vector", units="m", doc="lower corner of the zone")
    hi: List[float] = spec(kind="vector", units="m", doc="upper corner")
    direction: str = spec("+x", kind=str, choices=SPONGE_DIRECTIONS,
                          doc="the way waves travel into it: its damping grows from 0 at that entry to rate "
                              "at the far side, as ((distance in) / (zone length))^2")
    rate: float = spec(10.0, kind=float, lo=0.0, lo_open=True, units="1/s",
                       doc="the largest damping rate: u *= exp(-rate s^2 dt) (Altomare et al. 2017, Coast. Eng. 127)")


@dataclass
class Domain:
    lo: List[float] = spec(kind="vector", units="m", doc="particles leaving lo..hi are removed")
    hi: List[float] = spec(kind="vector", units="m", doc="upper corner")


@dataclass
class Run:
    end_time: float = spec(1.0, kind=float, lo=0.0, lo_open=True, units="s", doc="simulated time")
    output_interval: float = spec(0.01, kind=float, lo=0.0, lo_open=True, units="s", doc="probes.csv row interval")
    snapshot_interval: float = spec(0.0, kind=float, lo=0.0, units="s", doc="ParaView snapshots; 0: off")
    checkpoint_interval: float = spec(0.0, kind=float, lo=0.0, units="s", doc="checkpoints; 0: off")


@dataclass
class Probe:
    name: str = spec(kind=str, doc="column name in probes.csv")
    kind: str = spec(kind=str, choices=PROBE_KINDS, doc="what it measures (see the probe list)")
    position: Optional[List[float]] = spec(None, kind="vector", optional=True, units="m",
                                           doc="pressure: the point; pressure_sensor: the centre of its face, on the wall")
    normal: Optional[List[float]] = spec(None, kind="vector", optional=True,
                                         doc="pressure_sensor: the face's normal, pointing into the fluid")
    diameter: Optional[float] = spec(None, kind=float, lo=0.0, optional=True, units="m",
                                     doc="pressure_sensor: the diameter of its face (0: a point)")
    method: str = spec("nearest_wall", kind=str, choices=PRESSURE_METHODS,
                       doc="pressure: the nearest wall particle, or the weighted mean within re_nd")
    x: Optional[List[float]] = spec(None, kind=list, optional=True, units="m",
                                    doc="water_level: horizontal position")
    level: str = spec("contiguous", kind=str, choices=WATER_LEVELS,
                      doc="water_level: top of the water column connected to the bed, highest particle, "
                          f"or the equivalent depth (the water's volume per unit plan area, within {DEPTH_SUPPORT:g} l0)")
    wall: Optional[float] = spec(None, kind=float, optional=True, units="m",
                                 doc="front: x of the back wall's inner face")
    body: str = spec("leading", kind=str, choices=("leading", "connected"),
                     doc="front: the leading fluid particle, or the leading particle of the largest "
                         "connected body (pairs closer than 1.5 l0 linked; spray and droplets ahead of "
                         "the surge ignored)")
    frame: str = spec("", kind=str, doc="pressure, pressure_sensor, water_level: the moving solid (a [[motion]]'s "
                                        "solid) the probe is fixed to; its position, normal and gauge line are "
                                        "given where that solid was built; empty: fixed in the world")
    reference: Optional[float] = spec(None, kind=float, optional=True, doc="expected value (summary, plots)")


@dataclass
class Camera:
    position: List[float] = spec(kind="vector3", units="m", doc="eye")
    lookat: List[float] = spec(kind="vector3", units="m", doc="target")
    up: List[float] = spec([0.0, 0.0, 1.0], kind="vector3", doc="up direction")
    fov: float = spec(45.0, kind=float, lo=1.0, hi=170.0, doc="field of view [degrees]")


@dataclass
class Render:
    frame_interval: float = spec(0.02, kind=float, lo=0.0, units="s", doc="simulated seconds between frames; 0: none")
    # the frame's colour panel takes 150 px on the right and its scale bar needs height
    width: int = spec(1280, kind=int, lo=320, hi=8192, doc="frame width [px]")
    height: int = spec(720, kind=int, lo=240, hi=8192, doc="frame height [px]")
    color_by: str = spec("pressure", kind=str, choices=COLOR_FIELDS, doc="colour field")
    range: Optional[List[float]] = spec(None, kind=list, optional=True, doc="[min, max]; default auto")
    show_dummy: bool = spec(False, kind=bool, doc="draw dummy wall particles")
    fps: int = spec(30, kind=int, lo=1, hi=240, doc="video frames per second")
    video: str = spec("mp4", kind=str, choices=("mp4", "gif", "none"), doc="video format")
    camera: Optional[Camera] = spec(None, kind=Camera, optional=True, doc="3D only")


@dataclass
class Scene:
    particles: Particles = spec(kind=Particles, doc="dimension and spacing")
    domain: Domain = spec(kind=Domain, doc="the box particles live in")
    fluid: List[Fluid] = spec(kind=(list, Fluid), doc="fluid blocks")
    name: str = spec("", kind=str, doc="output folder renders/<name>/; default: the file name")
    description: str = spec("", kind=str, doc="free text")
    physics: Physics = spec(None, kind=Physics, optional=True, doc="material and gravity")
    wall: List[Wall] = spec([], kind=(list, Wall), doc="tanks and obstacles")
    motion: List[Motion] = spec([], kind=(list, Motion), doc="prescribed rigid motion of named walls")
    sponge: List[Sponge] = spec([], kind=(list, Sponge), doc="wave-absorbing zones")
    numerics: Numerics = spec(None, kind=Numerics, optional=True, doc="the method and its solver")
    run: Run = spec(None, kind=Run, optional=True, doc="duration and output intervals")
    probe: List[Probe] = spec([], kind=(list, Probe), doc="measurements written to probes.csv")
    render: Render = spec(None, kind=Render, optional=True, doc="frames and video")
    health: Health = spec(None, kind=Health, optional=True, doc="per-step checks and what they do")
    source_path: str = field(default="", metadata=dict(internal=True))

    def __post_init__(self):
        for name, cls in (("physics", Physics), ("numerics", Numerics), ("run", Run), ("render", Render),
                          ("health", Health)):
            if getattr(self, name) is None:
                setattr(self, name, cls())


# the sections, in the order scenes/README.md documents them (key prefix, section)
SECTIONS = (("", Scene), ("particles.", Particles), ("domain.", Domain), ("[[fluid]] ", Fluid), ("[[wall]] ", Wall),
            ("[[motion]] ", Motion),
            ("[[sponge]] ", Sponge), ("physics.", Physics), ("numerics.", Numerics), ("run.", Run), ("[[probe]] ", Probe),
            ("render.", Render), ("render.camera.", Camera), ("health.", Health))


# ---- validation ----------------------------------------------------------------------------
class _Checker:
    """Scene-level checks: messages prefixed with the scene file, or with the ``--set``
    argument that gave the key (``overrides``: dotted key -> the argument)."""

    def __init__(self, path: str, overrides=None):
        self.path = path
        self.overrides = overrides or {}

    def where(self, key: str) -> str:
        """Who gave ``key``: the ``--set`` argument that set it (or a table above it), else the file."""
        k = key or ""
        while k:
            if k in self.overrides:
                return f"--set {self.overrides[k]} (on {self.path})"
            k = k.rsplit(".", 1)[0] if "." in k else ""
        return self.path

    def fail(self, key: str, msg: str):
        raise SceneError(f"{self.where(key)}: {key}: {msg}" if key else f"{self.path}: {msg}")

    def bad(self, key, value, expected):
        try:
            options.bad(key, value, expected)
        except SettingError as exc:
            raise SceneError(f"{self.where(key)}: {exc}") from None

    def setting(self, exc: SettingError):
        return SceneError(f"{self.where(exc.key)}: {exc}")


def _dotted(parts):
    """['wall', '1', 'scale'] -> 'wall[1].scale' (the key path of the messages)."""
    out = ""
    for p in parts:
        out = f"{out}[{p}]" if p.isdigit() and out else (f"{out}.{p}" if out else p)
    return out


# A name that becomes a file or folder name (the scene's run folder, a probe's plot, a solid's
# forces plot) or a CSV column: letters, digits and _ . + - (a space inside), not starting
# with a dot, so that it can neither leave its folder (/, ..) nor break a CSV row (, " newline).
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_+\-][A-Za-z0-9_.+\- ]{0,99}$")
SAFE_NAME_TEXT = ("a name of letters, digits, '_', '.', '+', '-' and inner spaces (at most 100, not starting "
                  "with '.' or a space, nor ending in a space)")


def safe_name(name: str) -> bool:
    return bool(_SAFE_NAME.match(name)) and not name.endswith(" ")


def safe_file_stem(stem: str) -> str:
    """A scene file's name made a safe run name (its unsafe characters replaced by '_')."""
    out = "".join(ch if ch.isalnum() or ch in "_.+-" else "_" for ch in stem).lstrip(".")[:100]
    return out or "scene"


def _check_semantics(s: Scene, c: _Checker):
    d = s.particles.dim
    l0 = s.particles.l0

    def vec(val, key, n=d):
        if val is not None and len(val) != n:
            c.bad(key, val, f"an array of {n} numbers (dim = {d})")

    def box(lo, hi, key, lattice=True):
        vec(lo, key + ".lo")
        vec(hi, key + ".hi")
        for k in range(d):
            size = hi[k] - lo[k]
            if size < l0 * (1 - 1e-9):
                c.fail(key, f"box lo={lo}, hi={hi} is thinner than one particle spacing l0 = {l0} "
                            f"along axis {k}")
            n = size / l0
            if lattice and abs(n - round(n)) > 1e-6 * max(1.0, n):
                # a lattice of spacing l0 fills the box exactly only if it is a whole number of l0
                c.fail(key, f"size {size:.9g} along axis {k} is {n:.6g} particle spacings; it must be "
                            f"a whole number of l0 (e.g. l0 = {size / max(1, round(n)):.9g}, or adjust lo/hi)")

    def shape_keys(item, key):
        """lo/hi for a box or tank, a file or vertices for a mesh, never both kinds of key."""
        if item.type == "mesh":
            for k in ("lo", "hi"):
                if getattr(item, k) is not None:
                    c.fail(f"{key}.{k}", 'not used by type = "mesh" (the surface gives the shape)')
            if (item.file is None) == (item.vertices is None):
                c.fail(key, 'type = "mesh" needs exactly one of file (a mesh or polygon file) and vertices')
            if item.vertices is not None:
                if d != 2:
                    c.bad(f"{key}.vertices", item.vertices, "nothing in 3D (give a mesh file)")
                if len(item.vertices) < 3 or len(item.vertices[0]) != 2:
                    c.bad(f"{key}.vertices", item.vertices, "at least 3 points [x, y]")
            vec(item.translate, f"{key}.translate")
            mesh3d = item.file is not None and not item.file.lower().endswith(".csv")
            if item.rotate is not None and len(item.rotate) != (3 if mesh3d else 1):
                c.bad(f"{key}.rotate", item.rotate, "[rx, ry, rz] in degrees" if mesh3d else "[rz] in degrees")
            if d == 2 and mesh3d and item.section_axis is None:
                c.fail(f"{key}.section_axis", "required for a 3D mesh file in a 2D scene (the plane that "
                                               "cuts it: section_axis and section_at)")
            if not mesh3d or d == 3:
                if item.section_axis is not None:
                    c.fail(f"{key}.section_axis", "only for a 3D mesh file in a 2D scene")
            return
        if item.lo is None or item.hi is None:
            c.fail(f"{key}.{'lo' if item.lo is None else 'hi'}", f'required for type = "{item.type}"')
        defaults = {f.name: f.default for f in dataclasses.fields(item)}
        for k in MESH_KEYS:
            if getattr(item, k) != defaults[k]:
                c.fail(f"{key}.{k}", f'only for type = "mesh" (this entry is type = "{item.type}")')
        box(item.lo, item.hi, key)

    vec(s.physics.gravity, "physics.gravity")
    box(s.domain.lo, s.domain.hi, "domain", lattice=False)
    if not s.fluid:
        c.fail("fluid", "at least one [[fluid]] block is required")
    for i, f in enumerate(s.fluid):
        shape_keys(f, f"fluid[{i}]")
        vec(f.velocity, f"fluid[{i}].velocity")
    solids = set()
    for i, w in enumerate(s.wall):
        shape_keys(w, f"wall[{i}]")
        vec(w.moment_about, f"wall[{i}].moment_about")
        if w.name:
            if w.name in solids:
                c.bad(f"wall[{i}].name", w.name, "a name not used by another wall")
            if not safe_name(w.name):
                c.bad(f"wall[{i}].name", w.name, SAFE_NAME_TEXT)
            solids.add(w.name)
        elif w.moment_about is not None:
            c.fail(f"wall[{i}].moment_about", "only a named wall reports a moment: give it a name")
    moved = set()
    for i, m in enumerate(s.motion):
        key = f"motion[{i}]"
        if m.solid not in solids:
            c.bad(key + ".solid", m.solid, "the name of a [[wall]] (" + (", ".join(sorted(solids)) or "none is named")
                  + ")")
        if m.solid in moved:
            c.bad(key + ".solid", m.solid, "a solid no other [[motion]] moves")
        moved.add(m.solid)
        vec(m.amplitude, key + ".amplitude")
        vec(m.pivot, key + ".pivot")
        given = {f.name for f in dataclasses.fields(m) if getattr(m, f.name) != f.default}
        paddle = {"wave_height", "depth", "period", "ramp"}
        own = {"sine": {"amplitude", "rotation_amplitude", "period", "phase", "ramp"}, "table": {"file"},
               "piston": paddle, "flap": paddle}
        for k in sorted(given & set().union(*own.values()) - own[m.type]):
            c.fail(f"{key}.{k}", f'not used by type = "{m.type}"')
        needed = {"sine": ("period",), "piston": ("period", "wave_height", "depth"),
                  "flap": ("period", "wave_height", "depth", "pivot")}.get(m.type, ())
        for k in needed:
            if getattr(m, k) is None:
                c.fail(f"{key}.{k}", f'required for type = "{m.type}"' + (" (the hinge)" if k == "pivot" else ""))
        if m.type == "table" and m.file is None:
            c.fail(key + ".file", 'required for type = "table"')
        if d == 2 and m.axis is not None:
            c.fail(key + ".axis", "only in 3D (2D rotations are in the plane)")
        if m.axis is not None and not any(abs(a) > 0 for a in m.axis):
            c.bad(key + ".axis", m.axis, "a non-zero vector")
        if d == 3 and m.axis is None and m.type == "sine" and m.rotation_amplitude != 0.0:
            c.fail(key + ".axis", "required in 3D with a rotation_amplitude")
        if m.apply == "frame" and len(s.motion) > 1:
            c.fail(key + ".apply", 'a run in a moving frame ("frame") has that one [[motion]]: the other solids '
                                   'move with the frame')
    for i, z in enumerate(s.sponge):
        key = f"sponge[{i}]"
        box(z.lo, z.hi, key, lattice=False)
        if z.direction[1] == "z" and d == 2:
            c.bad(key + ".direction", z.direction, "+x, -x, +y or -y in 2D")
    names = set()
    for i, p in enumerate(s.probe):
        key = f"probe[{i}]"
        if not safe_name(p.name):
            c.bad(key + ".name", p.name, SAFE_NAME_TEXT)
        if p.name in names:
            c.bad(key + ".name", p.name, "a name not used by another probe")
        if p.name in RESERVED:
            c.bad(key + ".name", p.name, "a name other than the probes.csv base and diagnostic columns")
        names.add(p.name)
        if p.kind in ("pressure", "pressure_sensor") and p.position is None:
            c.fail(key + ".position", f"required for a {p.kind} probe")
        if p.kind == "pressure_sensor":
            for k in ("normal", "diameter"):
                if getattr(p, k) is None:
                    c.fail(f"{key}.{k}", "required for a pressure_sensor probe")
            vec(p.normal, key + ".normal")
            if not any(abs(v) > 0 for v in p.normal):
                c.bad(key + ".normal", p.normal, "a non-zero vector")
        elif p.normal is not None or p.diameter is not None:
            c.fail(key + (".normal" if p.normal is not None else ".diameter"), "only for a pressure_sensor probe")
        vec(p.position, key + ".position")
        if p.kind == "water_level":
            if p.x is None:
                c.fail(key + ".x", "required for a water_level probe (horizontal position)")
            vec(p.x, key + ".x", d - 1)
        if p.frame:
            if p.frame not in moved:
                c.bad(key + ".frame", p.frame, "the solid of a [[motion]] (" + (", ".join(sorted(moved)) or "none moves")
                      + ")")
            if p.kind not in ("pressure", "pressure_sensor", "water_level"):
                c.fail(key + ".frame", "only for pressure, pressure_sensor and water_level probes")
        if p.kind == "front" and p.wall is None:
            c.fail(key + ".wall", "required for a front probe (x of the back wall's inner face)")
    try:
        check_rules(d, s.physics.gravity, s.numerics)
    except SettingError as exc:
        raise SceneError(f"{c.path}: {exc}") from None
    r = s.render.range
    if r is not None and (len(r) != 2 or not r[0] < r[1]):
        c.bad("render.range", r, "[min, max] with min < max")


# ---- loading -------------------------------------------------------------------------------
def parse_override(text: str) -> Tuple[List[str], Any]:
    """``numerics.source=pnd`` -> (['numerics', 'source'], 'pnd'); values are TOML literals,
    bare words are strings."""
    if "=" not in text:
        raise SceneError(f"--set {text}: expected KEY.PATH=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise SceneError(f"--set {text}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def apply_override(raw: dict, path: List[str], value, origin: str):
    node = raw
    for depth, part in enumerate(path[:-1]):
        where = ".".join(path[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SceneError(f"--set {'.'.join(path)}: '{where}' needs an index 0..{len(node) - 1}")
            node = node[int(part)]
        else:
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            node = nxt
        if not isinstance(node, (dict, list)):
            raise SceneError(f"--set {'.'.join(path)}: '{where}' is not a table")
    last = path[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SceneError(f"--set {'.'.join(path)}: index out of range")
        node[int(last)] = value
    else:
        node[last] = value


def load_scene(path, overrides=()) -> Scene:
    """Read, override and validate a scene file; raises :class:`SceneError`."""
    path = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8-sig")  # a byte-order mark (Windows editors) is not part of the TOML
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: TOML syntax error: {exc}") from None
    given = {}
    for item in overrides:
        keys, value = parse_override(item)
        apply_override(raw, keys, value, path)
        given[_dotted(keys)] = item
    return scene_from_dict(raw, path, given)


def scene_from_dict(raw: dict, path: str = "<scene>", overrides=None) -> Scene:
    """A validated scene; ``numerics.method``'s preset fills the [numerics] keys not given.
    ``overrides``: the keys set on the command line (dotted key -> the ``--set`` argument),
    which a message about them names instead of the file."""
    c = _Checker(path, overrides)
    given = ()
    if isinstance(raw, dict) and isinstance(raw.get("numerics"), dict):
        given = tuple(raw["numerics"])
        raw = {**raw, "numerics": with_method(raw["numerics"])}
    try:
        scene = options.load_section(Scene, raw, "")
    except SettingError as exc:
        raise c.setting(exc) from None
    if not scene.name:
        scene.name = safe_file_stem(os.path.splitext(os.path.basename(path))[0])
    elif not safe_name(scene.name):
        c.bad("name", scene.name, SAFE_NAME_TEXT)
    scene.source_path = path
    _check_semantics(scene, c)
    try:
        check_given(scene.numerics, given)
    except SettingError as exc:
        raise c.setting(exc) from None
    return scene


def scene_to_dict(scene: Scene) -> dict:
    """The fully resolved configuration (defaults filled in), for summary.json."""
    d = dataclasses.asdict(scene)
    d.pop("source_path", None)
    return d
