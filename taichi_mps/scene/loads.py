"""Forces and moments on the named solids of a scene, and the fluid's momentum balance.

The solver books the impulse J_j every wall and dummy particle receives from the fluid over an
output interval T (:mod:`taichi_mps.solver.reaction`: the reaction of every momentum the
step exchanges with it).  With f_j = J_j / T, a named ``[[wall]]`` entry S gets

    F_S = sum_{j in S} f_j,        M_S = sum_{j in S} (r_j - c_S) x f_j

with c_S its ``moment_about`` point (default the origin): the interval's mean load.  In 2D F is
per metre of depth and M is the moment about the z axis, M_z = (x - c_x) F_y - (y - c_y) F_x.
A solid in prescribed motion takes its moment about the point that moves with it (c_S given
where it was built), in the world frame, and has a second row ``<name>@body``: the same load in
its own frame, R^T F and R^T M with R its rotation at the row's time.

The momentum balance (:class:`MomentumBalance`) checks the loads against the flow: with P the
fluid's momentum (a removed particle keeps the momentum it had when removed), M its mass and
J the impulse all solids received since the start,

    residual = P(t) - P(0) - M g t + J(t),

zero to round-off when the fluid's internal forces cancel in pairs; the default's corrected
pressure force does not cancel between fluid pairs, and the residual is its measure.
"""
from typing import List, NamedTuple

import numpy as np

from ..state import FLUID, REMOVED


class Load(NamedTuple):
    name: str
    force: np.ndarray    # (dim,)
    moment: np.ndarray   # (3,) in 3D; (1,) M_z in 2D


class SolidLoads:
    """The named solids of a scene and the particles (indices at t = 0) that make them."""

    def __init__(self, scene, owner, motions=()):
        """``motions``: the built scene's (wall index, ids, Motion) entries (the moving solids)."""
        d = scene.particles.dim
        self.dim = d
        self.solids = []
        moving = {w: m for w, _, m in (motions or ()) if m.apply == "walls"}
        for i, w in enumerate(scene.wall):
            if w.name:
                idx = np.flatnonzero(np.asarray(owner) == i)
                centre = np.array(w.moment_about if w.moment_about is not None else [0.0] * d, np.float64)
                self.solids.append((w.name, idx, centre, moving.get(i)))

    def __bool__(self):
        return bool(self.solids)

    @property
    def names(self) -> List[str]:
        return [s[0] for s in self.solids]

    def columns(self) -> List[str]:
        f = ["Fx", "Fy", "Fz"][: self.dim]
        m = ["Mx", "My", "Mz"] if self.dim == 3 else ["Mz"]
        return f + m

    def measure(self, x, f, t: float = 0.0) -> List[Load]:
        """Loads of every named solid from positions ``x`` and wall forces ``f`` (capacity, dim)
        at time ``t`` (the poses of the moving solids)."""
        out = []
        for name, idx, c, motion in self.solids:
            if motion is not None:
                c = motion.place(c[None, :], t)[0][0]
            fj = np.asarray(f[idx], np.float64)
            arm = np.asarray(x[idx], np.float64) - c
            force = fj.sum(axis=0)
            if self.dim == 3:
                moment = np.cross(arm, fj).sum(axis=0)
            else:
                moment = np.array([(arm[:, 0] * fj[:, 1] - arm[:, 1] * fj[:, 0]).sum()])
            out.append(Load(name, force, moment))
            if motion is not None:
                R = motion.pose(t).R
                out.append(Load(name + "@body", R.T @ force, R.T @ moment if self.dim == 3 else moment))
        return out


class MomentumBalance:
    """The fluid's momentum against gravity and the solids' impulse, from snapshots."""

    def __init__(self, scene, x0, kind0, v0=None):
        d = scene.particles.dim
        self.m = scene.physics.rho * scene.particles.l0 ** d
        g = scene.physics.gravity or [0.0] * (d - 1) + [-9.81]
        self.g = np.asarray(g, np.float64)
        fluid = np.asarray(kind0) == FLUID
        self.n_start = len(kind0)
        self.mass = self.m * int(fluid.sum())
        self.p0 = self.m * (np.zeros((int(fluid.sum()), d)) if v0 is None else np.asarray(v0)[fluid]).sum(axis=0)

    def measure(self, snap, t, solids_impulse) -> dict:
        """The balance at time ``t`` (vectors as lists; ``fraction``: |residual| / (M |g| t))."""
        kind = snap["kind"][: self.n_start]
        moving = (kind == FLUID) | (kind == REMOVED)  # only fluid is ever removed
        p = self.m * np.asarray(snap["v"][: self.n_start][moving], np.float64).sum(axis=0)
        change = p - self.p0
        gravity = self.mass * self.g * t
        residual = change - gravity + np.asarray(solids_impulse, np.float64)
        scale = self.mass * float(np.linalg.norm(self.g)) * t
        return {"change": change.tolist(), "gravity_impulse": gravity.tolist(),
                "solids_impulse": list(map(float, solids_impulse)), "residual": residual.tolist(),
                "fraction": float(np.linalg.norm(residual) / scale) if scale > 0 else float("nan")}


def displaced_volumes(scene, volumes) -> List[dict]:
    """Per mesh solid, the volume the lattice gives it (its inside sites, which the fluid is
    carved of, times l0^d: what its buoyancy is the weight of) against the mesh's own, the
    check a user makes for their geometry (README, "Geometry and loads")."""
    out = []
    for i, (lattice, mesh) in sorted((volumes or {}).items()):
        w = scene.wall[i]
        out.append({"wall": i, "name": w.name or "", "lattice_volume": float(lattice), "mesh_volume": float(mesh),
                    "error": float(lattice / mesh - 1.0) if mesh > 0 else float("nan")})
    return out


def volume_line(entry, dim) -> str:
    unit = "m^3" if dim == 3 else "m^2 (per metre)"
    name = f" ({entry['name']})" if entry["name"] else ""
    return (f"wall[{entry['wall']}]{name}: the lattice displaces {entry['lattice_volume']:.6g} {unit}, "
            f"the mesh encloses {entry['mesh_volume']:.6g} ({100 * entry['error']:+.2f}%)")
