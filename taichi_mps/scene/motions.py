"""From a scene's ``[[motion]]`` entries to the solver's motions (:mod:`taichi_mps.solver.motion`),
checked against the built particles: the table read and covering the run, and every moving
solid inside the domain over the whole run."""
import os

import numpy as np

from ..errors import SceneError
from ..solver.motion import SineMotion, TableMotion, box_corners, wave_maker

# poses sampled per period (sine) or per table interval, and at most, for the domain check
SAMPLES_PER_PERIOD = 64
MAX_SAMPLES = 20000


def read_table(path: str, dim: int, where: str):
    """(t, disp (n, dim), angle (n,) deg or None) of a motion table; a first row of words is a
    header, ``#`` starts a comment."""
    try:
        with open(path, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise SceneError(f"{where}: cannot read {path}: {exc.strerror or exc}") from None
    rows = []
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        cells = [c.strip() for c in text.replace(";", ",").split(",")]
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            if rows or any(_number(c) for c in cells):
                raise SceneError(f"{where}: {path} line {n}: expected numbers, got {text!r}") from None
            continue   # the header
    if len(rows) < 2:
        raise SceneError(f"{where}: {path}: at least two rows t, displacement ... are needed")
    width = {len(r) for r in rows}
    if len(width) != 1 or width.pop() not in (dim + 1, dim + 2):
        raise SceneError(f"{where}: {path}: every row needs {dim + 1} columns (t and {dim} displacements) or "
                         f"{dim + 2} (and an angle in degrees)")
    a = np.asarray(rows, np.float64)
    if not np.all(np.isfinite(a)):
        raise SceneError(f"{where}: {path}: a value is not finite")
    if not np.all(np.diff(a[:, 0]) > 0):
        raise SceneError(f"{where}: {path}: t must increase strictly from row to row")
    return a[:, 0], a[:, 1:dim + 1], (a[:, dim + 1] if a.shape[1] == dim + 2 else None)


def _number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def build_motions(scene, x, owner):
    """[(wall index, particle ids, Motion)] of the scene's ``[[motion]]`` entries, in order (the
    Motion's ``apply``: the entry's, walls or frame)."""
    d = scene.particles.dim
    by_name = {w.name: i for i, w in enumerate(scene.wall) if w.name}
    out = []
    for k, m in enumerate(scene.motion):
        where = f"{scene.source_path}: motion[{k}]"
        wall = by_name[m.solid]
        ids = np.flatnonzero(owner == wall)
        pts = x[ids]
        pivot = (np.asarray(m.pivot, np.float64) if m.pivot is not None
                 else 0.5 * (pts.min(0) + pts.max(0)))
        axis = m.axis if m.axis is not None else ([0.0, 1.0, 0.0] if m.type == "flap" else [0.0, 0.0, 1.0])
        if m.type != "table":   # periodic: the domain check samples each period
            times = np.linspace(0.0, scene.run.end_time,
                                int(min(MAX_SAMPLES, SAMPLES_PER_PERIOD * scene.run.end_time / m.period + 2)))
        if m.type in ("piston", "flap"):
            g = float(np.linalg.norm(scene.physics.gravity)) or 9.81
            motion = wave_maker(m.type, d, m.wave_height, m.period, m.depth, m.ramp, pivot, axis, g)
        elif m.type == "sine":
            amp = m.amplitude if m.amplitude is not None else [0.0] * d
            motion = SineMotion(d, amp, m.rotation_amplitude, pivot, axis, m.period, m.phase, m.ramp)
        else:
            path = m.file if os.path.isabs(m.file) else os.path.join(os.path.dirname(scene.source_path) or ".", m.file)
            t, disp, angle = read_table(path, d, f"{where}.file")
            if d == 3 and angle is not None and m.axis is None:
                raise SceneError(f"{where}.axis: required in 3D for a table with an angle column")
            motion = TableMotion(d, t, disp, np.zeros(len(t)) if angle is None else angle, pivot, axis)
            for when, what in ((0.0, "the start (t = 0)"), (scene.run.end_time, f"run.end_time = {scene.run.end_time:g} s")):
                if not motion.covers(when):
                    raise SceneError(f"{where}.file: {path} covers t = {t[0]:g} .. {t[-1]:g} s, not {what}")
            inner = t[(t >= 0.0) & (t <= scene.run.end_time)]
            mids = 0.5 * (t[1:] + t[:-1])
            times = np.concatenate([[0.0, scene.run.end_time], inner, mids[(mids > 0) & (mids < scene.run.end_time)]])
            times = times[:: max(1, len(times) // MAX_SAMPLES)]
        motion.apply = m.apply
        if m.apply == "walls":
            _check_swept(scene, motion, pts, times, f"{where}")
        out.append((wall, ids, motion))
    return out


def _check_swept(scene, motion, pts, times, where):
    """Refuse a motion that takes any of the solid's particles out of the domain: the corners of
    their bounding box at sampled poses (the rotated box holds the rotated particles)."""
    corners = box_corners(pts)
    dlo, dhi = np.asarray(scene.domain.lo), np.asarray(scene.domain.hi)
    l0 = scene.particles.l0
    for t in times:
        xc, _ = motion.place(corners, float(t))
        if np.any(xc < dlo + 0.5 * l0) or np.any(xc > dhi - 0.5 * l0):
            bad = xc.min(0), xc.max(0)
            raise SceneError(f"{where}: the solid leaves the domain at t = {t:.4g} s (its particles span "
                             f"{np.round(bad[0], 6).tolist()} .. {np.round(bad[1], 6).tolist()}, domain "
                             f"{list(scene.domain.lo)} .. {list(scene.domain.hi)}); enlarge domain.lo/hi "
                             f"or reduce the motion")
