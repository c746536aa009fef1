"""Atomic file writes: write to a temporary name in the same folder, fsync, rename.

A run killed at any moment leaves either the previous complete file or the new complete
file, never a truncated one.  Files get the permissions an ordinary ``open`` would give
them (0666 less the umask: 0644 by default), not ``mkstemp``'s private 0600.
"""
import json
import math
import os
import tempfile


def write_bytes(path, data: bytes):
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)  # reading the umask means setting it: put it straight back
    os.umask(mask)
    return mask


def write_text(path, text: str):
    write_bytes(path, text.encode("utf-8"))


def write_json(path, obj):
    """``obj`` as strict JSON: a non-finite number (NaN, inf: "none", as where a still tank
    can release no energy) is written as null, which every JSON parser reads."""
    write_text(path, json.dumps(_finite(obj), indent=2, sort_keys=False, default=_default, allow_nan=False) + "\n")


def _finite(o):
    import numpy as np

    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    return o


def _default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")
