"""Typed, validated scene configuration from TOML.

A scene file is parsed with ``tomllib`` and checked against the dataclasses below.  Each
field declares its type and allowed range or choices (``spec``); every error names the
file, the key path and what is allowed, and unknown keys get a did-you-mean::

    scenes/x.toml: numerics.source = "divergance": expected one of pnd, divergence, mixed

Overrides (``--set numerics.source=pnd``) are applied to the raw TOML before validation,
so they are checked exactly like the file.  See ``scenes/README.md`` for the format.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib


class SceneError(ValueError):
    """An invalid scene: the message names the file, the key path and what is allowed."""


def spec(default=dataclasses.MISSING, *, kind=None, lo=None, hi=None, lo_open=False,
         choices=None, length=None, optional=False, doc=""):
    """A dataclass field with its validation rule attached as metadata."""
    meta = dict(kind=kind, lo=lo, hi=hi, lo_open=lo_open, choices=choices, length=length,
                optional=optional, doc=doc)
    if isinstance(default, list):
        return field(default_factory=lambda d=default: list(d), metadata=meta)
    return field(default=default, metadata=meta)


# ---- sections -------------------------------------------------------------------------------
@dataclass
class Physics:
    rho: float = spec(1000.0, kind=float, lo=0.0, lo_open=True, doc="density [kg/m^3]")
    nu: float = spec(1.0e-6, kind=float, lo=0.0, doc="kinematic viscosity [m^2/s]")
    gravity: List[float] = spec(None, kind="vector", optional=True, doc="[m/s^2]; default -9.81 on the last axis")


@dataclass
class Particles:
    dim: int = spec(kind=int, choices=(2, 3))
    l0: float = spec(kind=float, lo=0.0, lo_open=True, doc="particle spacing [m]")


@dataclass
class Fluid:
    lo: List[float] = spec(kind="vector")
    hi: List[float] = spec(kind="vector")
    velocity: List[float] = spec(None, kind="vector", optional=True)


@dataclass
class Wall:
    type: str = spec(kind=str, choices=("tank", "box"))
    lo: List[float] = spec(kind="vector")
    hi: List[float] = spec(kind="vector")
    open_top: bool = spec(True, kind=bool, doc="tank only")
    wall_layers: int = spec(2, kind=int, lo=1, hi=8)
    dummy_layers: Optional[int] = spec(None, kind=int, lo=1, hi=8, optional=True,
                                       doc="default: ceil(re_nd/l0) - 1")


@dataclass
class Domain:
    lo: List[float] = spec(kind="vector")
    hi: List[float] = spec(kind="vector")


@dataclass
class Numerics:
    dt: float = spec(1.0e-3, kind=float, lo=0.0, lo_open=True, doc="time step, or its maximum with courant")
    courant: float = spec(0.0, kind=float, lo=0.0, hi=1.0, doc="0: fixed dt")
    re_nd: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, doc="radius/l0, number density")
    re_grad: float = spec(2.1, kind=float, lo=1.0, lo_open=True, hi=6.0, doc="radius/l0, gradient and divergence")
    re_lap: float = spec(3.1, kind=float, lo=1.0, lo_open=True, hi=6.0, doc="radius/l0, Laplacian")
    beta: float = spec(0.97, kind=float, lo=0.0, lo_open=True, hi=1.0)
    surface_count_ratio: float = spec(0.0, kind=float, lo=0.0, hi=1.0, doc="0: off")
    source: str = spec("mixed", kind=str, choices=("pnd", "divergence", "mixed"))
    source_gradient: str = spec("corrected", kind=str, choices=("standard", "corrected"))
    pressure_gradient: str = spec("corrected", kind=str, choices=("standard", "corrected"))
    gamma: Optional[float] = spec(None, kind=float, lo=0.0, hi=1.0, optional=True,
                                  doc="default 0.2 (pnd) / 0.05 (mixed)")
    compressibility: float = spec(0.0, kind=float, lo=0.0, hi=1.0)
    clamp_negative: bool = spec(True, kind=bool)
    cg_tol: Optional[float] = spec(None, kind=float, lo=0.0, lo_open=True, hi=1.0, optional=True,
                                   doc="default 1e-9 (f64) / 1e-6 (f32)")
    cg_max_iter: int = spec(2000, kind=int, lo=1, hi=10**7)
    guard: float = spec(1.0e-3, kind=float, lo=0.0, hi=1.0)
    pair_weights: bool = spec(True, kind=bool, doc="store PPE weights per pair: ~5x faster CG in 3D, ~2.4 KB/particle")
    skin: float = spec(0.3, kind=float, lo=0.0, hi=2.0,
                       doc="Verlet skin of the neighbour list in l0 (rebuilt after a skin/2 move); 0: every step")
    preconditioner: str = spec("auto", kind=str, choices=("auto", "jacobi", "ssor", "twolevel"),
                               doc="CG preconditioner; auto: twolevel on the CPU with pair weights from 3000 fluid+wall particles, else Jacobi")
    ssor_omega: float = spec(1.7, kind=float, lo=0.0, lo_open=True, hi=1.99,
                             doc="SSOR relaxation factor")
    collision: bool = spec(True, kind=bool)
    collision_ratio: float = spec(0.5, kind=float, lo=0.0, lo_open=True, hi=1.0)
    restitution: float = spec(0.2, kind=float, lo=0.0, hi=1.0)


@dataclass
class Run:
    end_time: float = spec(1.0, kind=float, lo=0.0, lo_open=True)
    output_interval: float = spec(0.01, kind=float, lo=0.0, lo_open=True, doc="probes.csv row interval")
    snapshot_interval: float = spec(0.0, kind=float, lo=0.0, doc="ParaView snapshots; 0: off")
    checkpoint_interval: float = spec(0.0, kind=float, lo=0.0, doc="0: off")


POLICIES = ("stop", "warn")


@dataclass
class Health:
    nonfinite: str = spec("stop", kind=str, choices=POLICIES, doc="NaN/Inf in x, u or p")
    courant: str = spec("stop", kind=str, choices=POLICIES)
    courant_limit: float = spec(1.0, kind=float, lo=0.0, lo_open=True, doc="max |u| dt / l0")
    move: str = spec("stop", kind=str, choices=POLICIES)
    max_move: float = spec(1.0, kind=float, lo=0.0, lo_open=True, doc="largest displacement per step, in l0")
    cg: str = spec("stop", kind=str, choices=POLICIES)
    cg_failures: int = spec(5, kind=int, lo=1, doc="consecutive unconverged solves")
    lost: str = spec("stop", kind=str, choices=POLICIES)
    lost_fraction: float = spec(0.01, kind=float, lo=0.0, hi=1.0, doc="of the initial fluid")
    retries: int = spec(4, kind=int, lo=0, hi=20, doc="dt halvings per step with adaptive dt")
    min_dt_ratio: float = spec(1e-3, kind=float, lo=0.0, hi=1.0,
                               doc="adaptive dt below this fraction of numerics.dt: blown up")


PROBE_KINDS = ("pressure", "surface_height", "surface_median", "water_level", "front",
               "kinetic_energy", "fluid_count", "density_error", "density_mean")


@dataclass
class Probe:
    name: str = spec(kind=str)
    kind: str = spec(kind=str, choices=PROBE_KINDS)
    position: Optional[List[float]] = spec(None, kind="vector", optional=True, doc="pressure")
    method: str = spec("nearest_wall", kind=str, choices=("nearest_wall", "kernel"), doc="pressure")
    x: Optional[List[float]] = spec(None, kind=list, optional=True, doc="water_level: horizontal position")
    level: str = spec("contiguous", kind=str, choices=("contiguous", "highest"),
                      doc="water_level: top of the water column connected to the bed, or highest particle")
    wall: Optional[float] = spec(None, kind=float, optional=True, doc="front: inner face of the back wall")
    reference: Optional[float] = spec(None, kind=float, optional=True)


@dataclass
class Camera:
    position: List[float] = spec(kind="vector3")
    lookat: List[float] = spec(kind="vector3")
    up: List[float] = spec([0.0, 0.0, 1.0], kind="vector3")
    fov: float = spec(45.0, kind=float, lo=1.0, hi=170.0)


@dataclass
class Render:
    frame_interval: float = spec(0.02, kind=float, lo=0.0, doc="simulated seconds; 0: no frames")
    width: int = spec(1280, kind=int, lo=16, hi=8192)
    height: int = spec(720, kind=int, lo=16, hi=8192)
    color_by: str = spec("pressure", kind=str, choices=("pressure", "speed", "number_density", "kind"))
    range: Optional[List[float]] = spec(None, kind=list, optional=True, doc="[min, max]; default auto")
    show_dummy: bool = spec(False, kind=bool)
    fps: int = spec(30, kind=int, lo=1, hi=240)
    video: str = spec("mp4", kind=str, choices=("mp4", "gif", "none"))
    camera: Optional[Camera] = spec(None, kind=Camera, optional=True)


@dataclass
class Scene:
    particles: Particles = spec(kind=Particles)
    domain: Domain = spec(kind=Domain)
    fluid: List[Fluid] = spec(kind=(list, Fluid))
    name: str = spec("", kind=str)
    description: str = spec("", kind=str)
    physics: Physics = spec(None, kind=Physics, optional=True)
    wall: List[Wall] = spec([], kind=(list, Wall))
    numerics: Numerics = spec(None, kind=Numerics, optional=True)
    run: Run = spec(None, kind=Run, optional=True)
    probe: List[Probe] = spec([], kind=(list, Probe))
    render: Render = spec(None, kind=Render, optional=True)
    health: Health = spec(None, kind=Health, optional=True)
    source_path: str = field(default="", metadata=dict(internal=True))

    def __post_init__(self):
        for name, cls in (("physics", Physics), ("numerics", Numerics), ("run", Run), ("render", Render),
                          ("health", Health)):
            if getattr(self, name) is None:
                setattr(self, name, cls())


# ---- validation ----------------------------------------------------------------------------
def _fmt(v):
    return f'"{v}"' if isinstance(v, str) else repr(v)


class _Checker:
    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, msg: str):
        raise SceneError(f"{self.path}: {key}: {msg}" if key else f"{self.path}: {msg}")

    def bad(self, key, value, expected):
        raise SceneError(f"{self.path}: {key} = {_fmt(value)}: expected {expected}")

    def section(self, cls, raw, key):
        if not isinstance(raw, dict):
            self.bad(key or "(top level)", raw, "a table")
        fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
        for k in raw:
            if k not in fields:
                near = difflib.get_close_matches(k, list(fields), n=1)
                hint = f"; did you mean '{near[0]}'?" if near else ""
                where = f"{key}.{k}" if key else k
                raise SceneError(f"{self.path}: unknown key '{where}'{hint} "
                                 f"(allowed: {', '.join(sorted(fields))})")
        out = {}
        for name, f in fields.items():
            sub = f"{key}.{name}" if key else name
            if name in raw:
                out[name] = self.value(f.metadata, raw[name], sub)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                self.fail(sub, "missing (required)")
        return cls(**out)

    def value(self, m, v, key):
        kind = m["kind"]
        if v is None and m["optional"]:
            return None
        if isinstance(kind, tuple):  # array of tables
            if not isinstance(v, list):
                self.bad(key, v, "an array of tables ([[...]])")
            return [self.section(kind[1], item, f"{key}[{i}]") for i, item in enumerate(v)]
        if dataclasses.is_dataclass(kind):
            return self.section(kind, v, key)
        if kind is bool:
            if not isinstance(v, bool):
                self.bad(key, v, "true or false")
            return v
        if kind is int:
            if isinstance(v, bool) or not isinstance(v, int):
                self.bad(key, v, self._range_text(m, "an integer"))
            self.check_range(m, v, key, "an integer")
            return v
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.bad(key, v, self._range_text(m, "a number"))
            v = float(v)
            if not math.isfinite(v):
                self.bad(key, v, self._range_text(m, "a finite number"))
            self.check_range(m, v, key, "a number")
            return v
        if kind is str:
            if not isinstance(v, str):
                self.bad(key, v, "a string" if not m["choices"] else "one of " + ", ".join(m["choices"]))
            if m["choices"] and v not in m["choices"]:
                self.bad(key, v, "one of " + ", ".join(m["choices"]))
            return v
        if kind in ("vector", "vector3", list):
            if not isinstance(v, list) or not v or not all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) for c in v):
                self.bad(key, v, "an array of numbers")
            if not all(math.isfinite(c) for c in v):
                self.bad(key, v, "an array of finite numbers")
            if kind == "vector3" and len(v) != 3:
                self.bad(key, v, "an array of 3 numbers")
            return [float(c) for c in v]
        raise AssertionError(kind)

    def _range_text(self, m, what):
        if m["choices"]:
            return "one of " + ", ".join(map(str, m["choices"]))
        parts = []
        if m["lo"] is not None:
            parts.append(f"{'>' if m['lo_open'] else '>='} {m['lo']}")
        if m["hi"] is not None:
            parts.append(f"<= {m['hi']}")
        return what + (" " + " and ".join(parts) if parts else "")

    def check_range(self, m, v, key, what):
        if m["choices"] and v not in m["choices"]:
            self.bad(key, v, self._range_text(m, what))
        lo, hi = m["lo"], m["hi"]
        if lo is not None and (v < lo or (m["lo_open"] and v == lo)):
            self.bad(key, v, self._range_text(m, what))
        if hi is not None and v > hi:
            self.bad(key, v, self._range_text(m, what))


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

    vec(s.physics.gravity, "physics.gravity")
    box(s.domain.lo, s.domain.hi, "domain", lattice=False)
    if not s.fluid:
        c.fail("fluid", "at least one [[fluid]] block is required")
    for i, f in enumerate(s.fluid):
        box(f.lo, f.hi, f"fluid[{i}]")
        vec(f.velocity, f"fluid[{i}].velocity")
    for i, w in enumerate(s.wall):
        box(w.lo, w.hi, f"wall[{i}]")
    names = set()
    for i, p in enumerate(s.probe):
        key = f"probe[{i}]"
        if p.name in names:
            c.bad(key + ".name", p.name, "a name not used by another probe")
        if p.name in ("t", "step", "dt", "cg_iterations", "cg_residual", "n_fluid", "n_removed"):
            c.bad(key + ".name", p.name, "a name other than the probes.csv base columns")
        names.add(p.name)
        if p.kind == "pressure" and p.position is None:
            c.fail(key + ".position", "required for a pressure probe")
        vec(p.position, key + ".position")
        if p.kind == "water_level":
            if p.x is None:
                c.fail(key + ".x", "required for a water_level probe (horizontal position)")
            vec(p.x, key + ".x", d - 1)
        if p.kind == "front" and p.wall is None:
            c.fail(key + ".wall", "required for a front probe (x of the back wall's inner face)")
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
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: TOML syntax error: {exc}") from None
    for item in overrides:
        keys, value = parse_override(item)
        apply_override(raw, keys, value, path)
    return scene_from_dict(raw, path)


def scene_from_dict(raw: dict, path: str = "<scene>") -> Scene:
    c = _Checker(path)
    scene = c.section(Scene, raw, "")
    if not scene.name:
        scene.name = os.path.splitext(os.path.basename(path))[0]
    scene.source_path = path
    _check_semantics(scene, c)
    return scene


def scene_to_dict(scene: Scene) -> dict:
    """The fully resolved configuration (defaults filled in), for summary.json."""
    d = dataclasses.asdict(scene)
    d.pop("source_path", None)
    return d
