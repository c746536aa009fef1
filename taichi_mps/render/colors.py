"""Colour maps and particle colouring (numpy): what each particle looks like in a frame.

Fluid is coloured by a field through viridis (perceptually uniform, readable in grey and
by colour-blind viewers); walls are a neutral grey so the flow stands out; dummies are
hidden unless asked for.
"""
import numpy as np

from ..state import DUMMY, FLUID, REMOVED, WALL

# viridis sampled at 9 stops (matplotlib's table), linearly interpolated in between
_VIRIDIS = np.array([
    [0.267004, 0.004874, 0.329415], [0.282623, 0.140926, 0.457517], [0.229739, 0.322361, 0.545706],
    [0.172719, 0.448791, 0.557885], [0.127568, 0.566949, 0.550556], [0.157851, 0.683765, 0.501686],
    [0.369214, 0.788888, 0.382914], [0.678489, 0.863742, 0.189503], [0.993248, 0.906157, 0.143936],
])
WALL_RGB = (0.62, 0.62, 0.64)
DUMMY_RGB = (0.80, 0.80, 0.82)
BACKGROUND_RGB = (1.0, 1.0, 1.0)
KIND_RGB = {FLUID: (0.16, 0.45, 0.80), WALL: WALL_RGB, DUMMY: DUMMY_RGB}
FIELDS = ("pressure", "speed", "number_density", "kind")
UNITS = {"pressure": "Pa", "speed": "m/s", "number_density": "", "kind": ""}


def viridis(t):
    t = np.clip(np.nan_to_num(np.asarray(t, np.float64), nan=0.0), 0.0, 1.0)
    s = t * (len(_VIRIDIS) - 1)
    i = np.minimum(s.astype(np.int64), len(_VIRIDIS) - 2)
    f = (s - i)[..., None]
    return _VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f


def field_values(snap, field):
    if field == "pressure":
        return snap["p"]
    if field == "speed":
        return np.sqrt((snap["v"] ** 2).sum(1))
    if field == "number_density":
        return snap["n"]
    if field == "kind":
        return snap["kind"].astype(np.float64)
    raise ValueError(f"color_by = {field!r}: expected one of {', '.join(FIELDS)}")


def particle_colors(snap, field, vrange=None, show_dummy=False):
    """(visible mask, (N, 3) colours, (vmin, vmax)) for one snapshot."""
    kind = snap["kind"]
    fluid = kind == FLUID
    visible = (kind != REMOVED) & ((kind != DUMMY) | show_dummy)
    rgb = np.zeros((len(kind), 3))
    rgb[kind == WALL] = WALL_RGB
    rgb[kind == DUMMY] = DUMMY_RGB
    if field == "kind":
        for k, c in KIND_RGB.items():
            rgb[kind == k] = c
        return visible, rgb, (0.0, 2.0)
    vals = field_values(snap, field)
    if vrange is None:
        fv = vals[fluid]
        lo, hi = (float(fv.min()), float(fv.max())) if fv.size else (0.0, 1.0)
        if not hi > lo:
            hi = lo + 1.0
    else:
        lo, hi = float(vrange[0]), float(vrange[1])
    rgb[fluid] = viridis((vals[fluid] - lo) / (hi - lo))
    return visible, rgb, (lo, hi)
