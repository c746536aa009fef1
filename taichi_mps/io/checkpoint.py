"""Checkpoints: the full particle state plus the clock, as a compressed .npz, atomically.

A resumed run loads positions, velocities, pressures (the CG warm start), kinds, the time
and the step count, so in f64 on the CPU it continues the same trajectory.
"""
import io
import os

import numpy as np

from .atomic import write_bytes

FORMAT = 1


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
    under its own name (``removed``, ``cg_total``, ...)."""
    with np.load(path) as z:
        if int(z["format"]) != FORMAT:
            raise ValueError(f"{path}: checkpoint format {int(z['format'])}, expected {FORMAT}")
        out = {k: z[k] for k in z.files}
    out["time"] = float(out["time"])
    out["steps"] = int(out["steps"])
    for k in [k for k in out if k.startswith("extra_")]:
        out[k[len("extra_"):]] = out.pop(k).item()
    return out


def latest(folder):
    """The newest checkpoint in ``folder`` (by step number in the name), or None."""
    if not os.path.isdir(folder):
        return None
    files = sorted(f for f in os.listdir(folder) if f.startswith("checkpoint_") and f.endswith(".npz"))
    return os.path.join(folder, files[-1]) if files else None
