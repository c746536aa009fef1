"""Shared test support: small tanks built with the public builder, the CLI in a subprocess."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from taichi_mps.scene import geometry as builder
from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import WALL


def tank_2d(l0=0.025, width=0.3, depth=0.3, freeboard=0.1, method="default", **params):
    fluid = builder.fluid_box([0.0, 0.0], [width, depth], l0)
    walls = builder.tank([0.0, 0.0], [width, depth + freeboard], l0)
    x, kind = builder.combine(fluid, walls)
    p = SolverParams.for_method(method, 2, l0, **params)
    lo = [-5 * l0, -5 * l0]
    hi = [width + 5 * l0, depth + freeboard + 0.5]
    return x, kind, p, lo, hi


def tank_3d(l0=0.05, width=0.3, depth=0.3, freeboard=0.1, method="default", **params):
    fluid = builder.fluid_box([0.0, 0.0, 0.0], [width, width, depth], l0)
    walls = builder.tank([0.0, 0.0, 0.0], [width, width, depth + freeboard], l0)
    x, kind = builder.combine(fluid, walls)
    p = SolverParams.for_method(method, 3, l0, **params)
    lo = [-5 * l0] * 3
    hi = [width + 5 * l0, width + 5 * l0, depth + freeboard + 0.5]
    return x, kind, p, lo, hi


def bottom_probe(x, kind, l0, width, dim):
    """Index of the first-layer wall particle nearest the centre of the tank bottom."""
    cand = np.flatnonzero((kind == WALL) & (np.abs(x[:, -1] + 0.5 * l0) < 1e-9))
    centre = np.full(dim - 1, width / 2)
    return int(cand[np.argmin(((x[cand, :-1] - centre) ** 2).sum(1))])


def make_sim(case):
    x, kind, p, lo, hi = case
    return Simulation(x, kind, p, lo, hi)


ROOT = Path(__file__).resolve().parent.parent

# a tiny 2D tank scene (6 x 6 fluid particles) for CLI and fault tests; RUN is its [run] table
TINY_HEAD = """
name = "tiny"
[particles]
dim = 2
l0 = 0.05
[domain]
lo = [-0.5, -0.5]
hi = [0.8, 1.5]
[[fluid]]
lo = [0.0, 0.0]
hi = [0.3, 0.3]
[[wall]]
type = "tank"
lo = [0.0, 0.0]
hi = [0.3, 0.4]
[numerics]
dt = 2e-3
[render]
frame_interval = 0.0
"""
RUN = """
[run]
end_time = 0.1
output_interval = 0.01
"""
TINY = TINY_HEAD + RUN


def tiny(tmp_path, extra="", name="tiny.toml", run=RUN):
    """Write the tiny scene (with ``extra`` TOML appended) to ``tmp_path/name``."""
    p = Path(tmp_path) / name
    p.write_text(TINY_HEAD + run + extra)
    return p


def summary(out):
    import json

    return json.loads((Path(out) / "summary.json").read_text())


def cli(*args, cwd=None, timeout=600, env_extra=None):
    """``python -m taichi_mps ARGS`` in a subprocess, with this checkout first on the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "taichi_mps", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def lattice(dim, side):
    """The integer indices of a side^dim cubic lattice, one row per site (times l0: positions)."""
    return np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)


def pressured_sim(x, kind, params, p, surface, loads=False):
    """A Simulation of particles ``x`` (kinds ``kind``) in the box [-1, 2]^d with neighbours
    built, pressures ``p`` and the PPE's free-surface flags ``surface`` set as a solve would
    leave them: for testing what reads them (pressure force, wall forces)."""
    dim = x.shape[1]
    sim = Simulation(x, kind, params, [-1.0] * dim, [2.0] * dim, loads=loads)
    sim.rebuild_neighbours()
    sim.state.p.from_numpy(p)
    f = np.zeros(sim.state.capacity, np.int32)
    f[:len(x)] = surface
    sim.ppe.surface.from_numpy(f)
    return sim


def moment_matrix(x, i, re):
    """Brute force, float64: particle i's neighbours within ``re`` (indices), their w/|r|^2 and
    C_i = sum_j w_ij r_ij (x) r_ij / |r_ij|^2 (w = re/r - 1, the MPS weight; not normalised)."""
    r = x - x[i]
    d = np.linalg.norm(r, axis=1)
    nb = np.flatnonzero((d > 0) & (d < re))
    wr = (re / d[nb] - 1.0) / d[nb] ** 2
    C = (wr[:, None, None] * r[nb][:, :, None] * r[nb][:, None, :]).sum(0)
    return nb, wr, C
