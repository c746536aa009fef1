"""Checkpoints: the full particle state plus the clock, as a compressed .npz, atomically.

A resumed run loads positions, velocities, pressures (the CG warm start), kinds, the time
and the step count, so in f64 on the CPU it continues the same trajectory.
"""
import io
import os

import numpy as np

from .atomic import write_bytes

FORMAT = 1


def save(path, snap: dict, time: float, steps: int, extra: dict):
    buf = io.BytesIO()
    np.savez_compressed(buf, format=FORMAT, x=snap["x"], v=snap["v"], p=snap["p"], kind=snap["kind"],
                        time=np.float64(time), steps=np.int64(steps),
                        **{f"extra_{k}": np.asarray(v) for k, v in extra.items()})
    write_bytes(path, buf.getvalue())


def load(path) -> dict:
    with np.load(path) as z:
        if int(z["format"]) != FORMAT:
            raise ValueError(f"{path}: checkpoint format {int(z['format'])}, expected {FORMAT}")
        out = {k: z[k] for k in z.files}
    out["time"] = float(out["time"])
    out["steps"] = int(out["steps"])
    return out


def latest(folder):
    """The newest checkpoint in ``folder`` (by step number in the name), or None."""
    if not os.path.isdir(folder):
        return None
    files = sorted(f for f in os.listdir(folder) if f.startswith("checkpoint_") and f.endswith(".npz"))
    return os.path.join(folder, files[-1]) if files else None
