"""Checkpoints: the full particle state plus the clock, as a compressed .npz, atomically.

A resumed run loads positions, velocities, pressures (the CG warm start), kinds, the time
and the step count, so in f64 on the CPU it continues the same trajectory.  A checkpoint
also carries the run's ``fingerprint`` (what defines the trajectory), which a resume
compares with its own.
"""
import io
import math
import os

import numpy as np

from ..state import FLUID, REMOVED, Kind
from .atomic import write_bytes

FORMAT = 2   # 2: the fingerprint; format 1 files (no fingerprint) still load


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded (names the file and what is wrong)."""


# the particle arrays; every other entry of a state dict is a scalar stored as extra_<key>
ARRAYS = ("x", "v", "p", "kind")
# arrays a state dict may hold: the solids' impulse of the interval under way (a run with loads)
OPTIONAL_ARRAYS = ("impulse",)


def save(path, state: dict, extra: dict):
    """Write ``state`` (a simulation's ``state_dict()``: arrays x, v, p, kind, the time, the
    step and counters) and ``extra`` (the run's own counters) to ``path``."""
    buf = io.BytesIO()
    arrays = ARRAYS + tuple(k for k in OPTIONAL_ARRAYS if k in state)
    scalars = {k: v for k, v in state.items() if k not in arrays + ("time", "steps")}
    scalars.update(extra)
    np.savez_compressed(buf, format=FORMAT, **{k: state[k] for k in arrays},
                        time=np.float64(state["time"]), steps=np.int64(state["steps"]),
                        **{f"extra_{k}": np.asarray(v) for k, v in scalars.items()})
    write_bytes(path, buf.getvalue())


def load(path) -> dict:
    """The stored entries: the arrays, ``time`` (float), ``steps`` (int) and every scalar
    under its own name (``removed``, ``cg_total``, ``fingerprint``, ...); raises
    :class:`CheckpointError` for a truncated, foreign or incomplete file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except Exception as exc:  # zip, pickle, OS and value errors alike: not a checkpoint
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    missing = [k for k in ("format",) + ARRAYS + ("time", "steps") if k not in out]
    if missing:
        raise CheckpointError(f"{path}: not a checkpoint (missing {', '.join(missing)})")
    fmt = int(out.pop("format"))
    if fmt not in (1, FORMAT):
        raise CheckpointError(f"{path}: checkpoint format {fmt}, this version reads 1 and {FORMAT}")
    out["time"] = float(out["time"])
    out["steps"] = int(out["steps"])
    for k in [k for k in out if k.startswith("extra_")]:
        out[k[len("extra_"):]] = out.pop(k).item()
    n = len(out["x"])
    if any(len(out[k]) != n for k in ARRAYS + OPTIONAL_ARRAYS if k in out):
        raise CheckpointError(f"{path}: the particle arrays differ in length")
    _check_contents(path, out)
    return out


def _check_contents(path, out):
    """A checkpoint whose contents cannot be a state of a run is refused like a corrupt one."""
    kind = np.asarray(out["kind"])
    if not np.issubdtype(kind.dtype, np.integer) or not np.isin(kind, [int(k) for k in Kind]).all():
        raise CheckpointError(f"{path}: particle kinds other than {', '.join(k.name for k in Kind)}")
    if not (kind == FLUID).any():
        raise CheckpointError(f"{path}: no fluid particle left")
    alive = kind != REMOVED
    for k in ("x", "v", "p") + tuple(k for k in OPTIONAL_ARRAYS if k in out):
        a = np.asarray(out[k], float)
        if not np.isfinite(a[alive]).all():
            raise CheckpointError(f"{path}: non-finite {k} of a particle")
    if not (math.isfinite(out["time"]) and out["time"] >= 0.0):
        raise CheckpointError(f"{path}: time = {out['time']!r}, expected a finite time >= 0")
    if out["steps"] < 0 or (out["steps"] == 0) != (out["time"] == 0.0):
        raise CheckpointError(f"{path}: steps = {out['steps']} at time {out['time']!r}")
    for k in ("removed", "cg_total", "unconverged", "list_builds"):
        v = out.get(k)
        if v is not None and not (isinstance(v, (int, np.integer)) and v >= 0):
            raise CheckpointError(f"{path}: {k} = {v!r}, expected a count >= 0")


def all_in(folder):
    """The checkpoints in ``folder``, newest first (by step number in the name)."""
    if not os.path.isdir(folder):
        return []
    files = sorted((f for f in os.listdir(folder) if f.startswith("checkpoint_") and f.endswith(".npz")),
                   reverse=True)
    return [os.path.join(folder, f) for f in files]


def latest(folder):
    """The newest checkpoint in ``folder``, or None."""
    files = all_in(folder)
    return files[0] if files else None


def latest_valid(folder, warn=None):
    """(path, data) of the newest checkpoint in ``folder`` that loads, or (None, None);
    ``warn(message)`` is told of each newer one skipped."""
    for path in all_in(folder):
        try:
            return path, load(path)
        except CheckpointError as exc:
            if warn is not None:
                warn(f"skipping {exc}")
    return None, None
