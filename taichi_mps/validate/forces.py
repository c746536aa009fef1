"""Loads on solids against hydrostatics: the side-wall force 1/2 rho g H^2 (per metre; times
the width in 3D), its moment about the wall's foot rho g H^3/6, the buoyancy rho g V on a fixed
submerged box (2D, 3D) and sphere (3D, a mesh), and the
vertical reaction of all the tank's walls together, the water's weight.

Each case is measured twice:

* ``prescribed`` -- the exact hydrostatic field p = rho g (H - z) set on the particles at
  rest (no step taken): the error of the force discretisation alone
  (:mod:`taichi_mps.solver.reaction`);
* ``simulated`` -- the package default method (or ``run``'s further ``numerics``) from rest for
  ``settle`` seconds, the loads
  averaged over the last half (the pressure noise and the still-water compression of the
  solver included).

The tank is built of named boxes; a side wall owns the corner particles below and beside it
(it reaches under the floor): the pairs across a corner belong to the solid that owns the
particles there, and an analytic side-wall force is that of a wall reaching the corner.
"""
import os

import numpy as np

from ..io import forces_csv
from ..scene.build import build
from ..scene.loads import SolidLoads
from ..scene.schema import scene_from_dict
from ..solver.simulation import Simulation
from ..state import DUMMY
from .report import Report

RHO, G = 1000.0, 9.81
# the sum over every named solid: the tank's whole reaction, the water's weight
ALL = "all walls"


def _walls(dim, W, D, T, top, extra=()):
    if dim == 2:
        walls = [{"type": "box", "name": "left", "lo": [-T, -T], "hi": [0.0, top], "moment_about": [0.0, 0.0]},
                 {"type": "box", "name": "right", "lo": [W, -T], "hi": [W + T, top], "moment_about": [W, 0.0]},
                 {"type": "box", "name": "floor", "lo": [0.0, -T], "hi": [W, 0.0]}]
    else:
        walls = [{"type": "box", "name": "left", "lo": [-T, -T, -T], "hi": [0.0, D + T, top],
                  "moment_about": [0.0, 0.0, 0.0]},
                 {"type": "box", "name": "right", "lo": [W, -T, -T], "hi": [W + T, D + T, top],
                  "moment_about": [W, 0.0, 0.0]},
                 {"type": "box", "name": "front", "lo": [0.0, -T, -T], "hi": [W, 0.0, top]},
                 {"type": "box", "name": "back", "lo": [0.0, D, -T], "hi": [W, D + T, top]},
                 {"type": "box", "name": "floor", "lo": [0.0, 0.0, -T], "hi": [W, D, 0.0]}]
    return walls + list(extra)


def cases(quick, numerics=None):
    """(label, raw scene, depth H, {solid: (component, reference)}); ``numerics``: further
    [numerics] values for every case (another method's loads; the package default without)."""
    out = []
    for dim in (2, 3):
        l0 = (0.02 if quick else 0.01) if dim == 2 else (0.025 if quick else 0.0125)
        H, W, D, T = 0.2, 0.2, 0.2, 6 * l0
        width = 1.0 if dim == 2 else D
        dt = 0.1 * l0
        settle = (1.0 if quick else 3.0) if dim == 2 else (0.6 if quick else 2.0)
        zero = [0.0] * dim
        base = {"particles": {"dim": dim, "l0": l0}, "physics": {"rho": RHO, "gravity": zero[:-1] + [-G]},
                "domain": {"lo": [-0.3] * dim, "hi": [0.6] * dim}, "numerics": dict(numerics or {}, dt=dt),
                "run": {"end_time": settle, "output_interval": 0.02}, "render": {"frame_interval": 0.0}}
        tank = dict(base, fluid=[{"lo": zero, "hi": ([W, D] if dim == 3 else [W]) + [H]}],
                    wall=_walls(dim, W, D, T, H + 0.1))
        side, moment = 0.5 * RHO * G * H ** 2 * width, RHO * G * H ** 3 / 6 * width
        refs = {"left": [("Fx", -side), ("M" + ("y" if dim == 3 else "z"), moment if dim == 2 else -moment)],
                "right": [("Fx", side), ("M" + ("y" if dim == 3 else "z"), -moment if dim == 2 else moment)],
                ALL: [("F" + "xyz"[dim - 1], -RHO * G * H * W * width)]}
        out.append((f"{dim}D tank walls", tank, H, refs))
        # a fixed box submerged at mid-depth (whole numbers of l0)
        blo = [0.06, 0.08] if dim == 2 else [0.05, 0.05, 0.075]
        bhi = [0.14, 0.12] if dim == 2 else [0.15, 0.1, 0.125]
        vol = float(np.prod(np.subtract(bhi, blo)))
        box = dict(base, fluid=tank["fluid"], wall=_walls(dim, W, D, T, H + 0.1) + [
            {"type": "box", "name": "block", "lo": blo, "hi": bhi}])
        out.append((f"{dim}D buoyancy, box", box, H, {"block": [("F" + "xyz"[dim - 1], RHO * G * vol)]}))
        if dim == 3:
            out.append(("3D buoyancy, sphere", dict(base, fluid=tank["fluid"], wall=_walls(dim, W, D, T, H + 0.1) + [
                {"type": "mesh", "name": "sphere", "file": "sphere.stl"}]), H, {"sphere": None}))
    return out


def _sphere(folder, centre=(0.1, 0.1, 0.1), radius=0.06):
    """An icosphere STL (1,280 triangles) in ``folder``; returns its volume (the reference)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    m.apply_translation(centre)
    os.makedirs(folder, exist_ok=True)
    m.export(os.path.join(folder, "sphere.stl"))
    return float(m.volume)


def prescribed_loads(scene, depth):
    """Loads of the named solids with p = rho g (depth - z) on every fluid and wall particle
    below the surface (0 above), no step taken."""
    built = build(scene)
    x = built.x
    sim = Simulation(x, built.kind, built.params, scene.domain.lo, scene.domain.hi, v=built.v,
                     solids=built.regions, loads=True)
    try:
        st = sim.state_dict()
        z = st["x"][:, -1]
        p = np.where((st["kind"] != DUMMY) & (z < depth), RHO * G * (depth - z), 0.0)
        p[len(x):] = 0.0
        st["p"] = p
        sim.load_state_dict(st)
        loads = SolidLoads(scene, built.owner).measure(st["x"], sim.wall_forces())
    finally:
        sim.release()
    out = {ld.name: _components(scene.particles.dim, ld) for ld in loads}
    out[ALL] = {c: sum(v[c] for v in out.values()) for c in next(iter(out.values()))}
    return out


def _components(dim, load):
    f = dict(zip(["Fx", "Fy", "Fz"][:dim], load.force))
    f.update(zip(["Mx", "My", "Mz"] if dim == 3 else ["Mz"], load.moment))
    return f


def simulated_loads(scene, out_dir, execute):
    """Run the scene from rest; the loads averaged over the last half, and their std."""
    summ = execute(scene, out_dir)
    data = forces_csv.read(os.path.join(out_dir, "forces.csv"))
    out = {}
    for name, cols in data.items():
        t = np.array(cols["t"])
        half = t >= 0.5 * t[-1]
        out[name] = {c: (float(np.mean(np.array(v)[half])), float(np.std(np.array(v)[half])))
                     for c, v in cols.items() if c != "t"}
    total = {c: np.sum([np.array(cols[c]) for cols in data.values()], axis=0) for c in next(iter(data.values()))
             if c != "t"}
    t = np.array(next(iter(data.values()))["t"])
    half = t >= 0.5 * t[-1]
    out[ALL] = {c: (float(np.mean(v[half])), float(np.std(v[half]))) for c, v in total.items()}
    return out, summ


def run(out_dir, execute, quick=False, plots=True, numerics=None):
    rep = Report(out_dir, "Loads on solids against hydrostatics")
    rep.text(__doc__.split("\n\n", 1)[1])
    rows, results = [], {}
    for label, raw, depth, refs in cases(quick, numerics):
        folder = os.path.join(out_dir, label.replace(" ", "_").replace(",", ""))
        if "sphere" in refs:
            refs = {"sphere": [("Fz", RHO * G * _sphere(folder))]}
        scene = scene_from_dict(raw, os.path.join(folder, "scene.toml"))
        scene.name = label
        static = prescribed_loads(scene, depth)
        sim, summ = simulated_loads(scene, os.path.join(folder, "run"), execute)
        for solid, checks in refs.items():
            for comp, ref in checks:
                a = static[solid][comp]
                b, sd = sim[solid][comp]
                results[(label, solid, comp)] = {"reference": ref, "prescribed": a, "simulated": b, "std": sd,
                                                 "status": summ["status"]}
                rows.append([label, f"l0 = {scene.particles.l0:g}, H/l0 = {depth / scene.particles.l0:.0f}",
                             solid, comp, f"{ref:.5g}", f"{a:.5g}", f"{100 * (a / ref - 1):+.2f}%",
                             f"{b:.5g} ± {sd:.2g}", f"{100 * (b / ref - 1):+.2f}%", summ["status"]])
    method = "the package default method" + (f" with [numerics] {numerics}" if numerics else "")
    rep.table("Loads against hydrostatics (N, N m; 2D per metre). Simulated: mean ± std over the last "
              f"half of the run, {method} from rest.",
              ["case", "resolution", "solid", "component", "reference", "prescribed p", "error",
               "simulated", "error", "status"], rows)
    rep.write()
    return rep, results


def headline(results):
    """The summary table's rows (:mod:`.summary`): every simulated load against hydrostatics."""
    out = []
    for (label, solid, comp), r in results.items():
        err = r["simulated"] / r["reference"] - 1
        out.append((f"hydrostatics, {label}", f"{solid} {comp}, simulated from rest", f"{100 * err:+.2f}%",
                    "within 2%", abs(err) <= 0.02 and r["status"] == "completed"))
    return out
