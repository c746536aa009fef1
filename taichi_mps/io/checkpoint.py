"""Checkpoints: the full particle state plus the clock, as a compressed .npz, atomically.

A resumed run loads positions, velocities, pressures (the CG warm start), kinds, the time
and the step count, so in f64 on the CPU it continues the same trajectory.  A checkpoint
also carries the run's ``fingerprint`` (what defines the trajectory), which a resume
compares with its own.
"""
import io
import os

import numpy as np

from .atomic import write_bytes

FORMAT = 2   # 2: the fingerprint; format 1 files (no fingerprint) still load


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded (names the file and what is wrong)."""


# the particle arrays; every other entry of a state dict is a scalar stored as extra_<key>
ARRAYS = ("x", "v", "p", "kind")


def save(path, state: dict, extra: dict):
    """Write ``state`` (a simulation's ``state_dict()``: arrays x, v, p, kind, the time, the
    step and counters) and ``extra`` (the run's own counters) to ``path``."""
    buf = io.BytesIO()
    scalars = {k: v for k, v in state.items() if k not in ARRAYS + ("time", "steps")}
    scalars.update(extra)
    np.savez_compressed(buf, format=FORMAT, **{k: state[k] for k in ARRAYS},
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
    if any(len(out[k]) != n for k in ARRAYS):
        raise CheckpointError(f"{path}: the particle arrays differ in length")
    return out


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
