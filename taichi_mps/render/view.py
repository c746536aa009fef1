"""Where things land in a frame: the 2D world-to-pixel map and the 3D camera.

Pixel coordinates have their origin at the bottom-left, x right, y up; the frame image is
flipped once when it is finished.  A right-hand panel (``PANEL`` pixels) holds the colour
bar and a top band the time stamp, so the particles never sit under the annotations.
"""
import math
from dataclasses import dataclass

import numpy as np

PANEL = 150
TOP = 40
MARGIN = 12


@dataclass
class View2D:
    """Uniform scale (no squashing): ``pixel = offset + (x - lo) * scale``."""

    width: int
    height: int
    lo: np.ndarray
    hi: np.ndarray
    scale: float
    offset: np.ndarray

    @classmethod
    def fit(cls, lo, hi, width, height):
        lo = np.asarray(lo, np.float64)
        hi = np.asarray(hi, np.float64)
        span = np.maximum(hi - lo, 1e-12)
        aw = width - PANEL - 2 * MARGIN
        ah = height - TOP - 2 * MARGIN
        scale = min(aw / span[0], ah / span[1])
        used = span * scale
        offset = np.array([MARGIN + (aw - used[0]) / 2, MARGIN + (ah - used[1]) / 2])
        return cls(width, height, lo, hi, scale, offset)

    def to_pixels(self, x):
        return self.offset + (np.asarray(x)[:, :2] - self.lo) * self.scale


@dataclass
class Camera3D:
    position: np.ndarray
    lookat: np.ndarray
    up: np.ndarray
    fov: float  # vertical, degrees

    @classmethod
    def frame_box(cls, lo, hi, fov=40.0, direction=(1.0, -1.7, 0.9)):
        """A camera that sees the whole box [lo, hi] (z up) from ``direction``."""
        lo = np.asarray(lo, np.float64)
        hi = np.asarray(hi, np.float64)
        centre = (lo + hi) / 2
        radius = 0.5 * np.linalg.norm(hi - lo)
        d = np.asarray(direction, np.float64)
        d /= np.linalg.norm(d)
        dist = 1.08 * radius / math.sin(math.radians(fov) / 2)
        return cls(centre + d * dist, centre, np.array([0.0, 0.0, 1.0]), fov)

    @classmethod
    def from_config(cls, cfg):
        return cls(np.array(cfg.position, float), np.array(cfg.lookat, float), np.array(cfg.up, float), cfg.fov)

    def basis(self):
        """(right, up, forward) unit vectors of the camera."""
        f = self.lookat - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r = r / np.linalg.norm(r)
        u = np.cross(r, f)
        return r, u, f
