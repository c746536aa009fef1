"""Probes against hand-built snapshots with known answers."""
import numpy as np
import pytest

from taichi_mps.config import Probe as ProbeCfg
from taichi_mps.probes import Probe
from taichi_mps.state import FLUID, WALL


def _column_with_droplet(l0):
    # a 2D water column 10 particles high at x = 0, a droplet 5 l0 above it, a wall far away
    z = (np.arange(10) + 0.5) * l0
    x = np.stack([np.zeros(10), z], 1)
    drop = np.array([[0.2 * l0, z[-1] + 5 * l0]])
    wall = np.array([[5.0, -0.5 * l0]])
    pts = np.vstack([x, drop, wall])
    kind = np.array([FLUID] * 11 + [WALL], np.int32)
    return {"x": pts, "kind": kind, "v": np.zeros_like(pts), "p": np.zeros(len(pts)), "n": np.zeros(len(pts))}


@pytest.mark.parametrize("level, expected", [("contiguous", 10.0), ("highest", 15.0)])
def test_water_level_contiguous_ignores_spray(level, expected):
    l0 = 0.01
    snap = _column_with_droplet(l0)
    cfg = ProbeCfg(name="H", kind="water_level", x=[0.0], level=level)
    probe = Probe(cfg, l0, 2, 1000.0, snap["x"], snap["kind"])
    assert probe(snap) == pytest.approx(expected * l0, rel=1e-12)


def test_water_level_dry_gauge_reads_zero():
    l0 = 0.01
    snap = _column_with_droplet(l0)
    probe = Probe(ProbeCfg(name="H", kind="water_level", x=[1.0]), l0, 2, 1000.0, snap["x"], snap["kind"])
    assert probe(snap) == 0.0
