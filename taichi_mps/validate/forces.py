"""Loads on solids against hydrostatics: the side-wall force 1/2 rho g H^2 (per metre; times
the width in 3D), its moment about the wall's foot rho g H^3/6, the buoyancy rho g V on a fixed
submerged box (2D, 3D), cylinder (2D, a polygon) and sphere (3D, a mesh), and the reaction of
all the tank's walls together: vertically the water's weight, horizontally nothing.  Beside
them the fluid's momentum balance (:class:`taichi_mps.scene.loads.MomentumBalance`) of every
run, a 2D dam break included: what the solids received against the fluid's momentum change
and its weight's impulse.  The full run repeats every case at three spacings in 2D and two in
3D (:data:`SPACINGS`) and gives the observed order.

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


# the spacings of each dimension: the quick one, and the three of the full run (halved twice in
# 2D; in 3D a third, 6.25 mm, is ~100k particles and ~1.5 h here, so two)
SPACINGS = {2: {"quick": (0.02,), "full": (0.02, 0.01, 0.005)},
            3: {"quick": (0.025,), "full": (0.025, 0.0125)}}
# the cylinder (2D polygon): centre and radius, m (8 l0 at 6.25 mm ... 2.5 l0 at 20 mm)
CYLINDER = ((0.1, 0.1), 0.05)


def _polygon_circle(centre, radius, n=96):
    a = 2 * np.pi * np.arange(n) / n
    return [[centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)] for t in a]


def cases(quick, numerics=None, spacing=None):
    """(label, raw scene, depth H, {solid: (component, reference)}) at each dimension's
    ``spacing`` (default: its first); ``numerics``: further [numerics] values for every case
    (another method's loads; the package default without).  Depth NaN: no hydrostatic
    reference (the dam break, checked by its momentum balance alone)."""
    out = []
    for dim in (2, 3):
        l0 = (spacing or {}).get(dim, SPACINGS[dim]["quick" if quick else "full"][0])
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
        weight = RHO * G * H * W * width
        refs = {"left": [("Fx", -side), ("M" + ("y" if dim == 3 else "z"), moment if dim == 2 else -moment)],
                "right": [("Fx", side), ("M" + ("y" if dim == 3 else "z"), -moment if dim == 2 else moment)],
                ALL: [("F" + "xyz"[dim - 1], -weight), ("Fx", 0.0, weight)]}
        out.append((f"{dim}D tank walls", tank, H, refs))
        # a fixed box submerged at mid-depth (whole numbers of l0)
        blo = [0.06, 0.08] if dim == 2 else [0.05, 0.05, 0.075]
        bhi = [0.14, 0.12] if dim == 2 else [0.15, 0.1, 0.125]
        vol = float(np.prod(np.subtract(bhi, blo)))
        box = dict(base, fluid=tank["fluid"], wall=_walls(dim, W, D, T, H + 0.1) + [
            {"type": "box", "name": "block", "lo": blo, "hi": bhi}])
        out.append((f"{dim}D buoyancy, box", box, H, {"block": [("F" + "xyz"[dim - 1], RHO * G * vol)]}))
        if dim == 2:
            (cx, cy), r = CYLINDER
            cyl = dict(base, fluid=tank["fluid"], wall=_walls(dim, W, D, T, H + 0.1) + [
                {"type": "mesh", "name": "cylinder", "vertices": _polygon_circle((cx, cy), r)}])
            out.append(("2D buoyancy, cylinder", cyl, H, {"cylinder": [("Fy", RHO * G * np.pi * r * r)]}))
            # a dam break (a column 0.06 m wide, H high): the momentum balance only
            dam = dict(base, fluid=[{"lo": zero, "hi": [0.06, H]}], wall=_walls(dim, W, D, T, H + 0.1),
                       run=dict(base["run"], end_time=0.6 if quick else 1.0))
            out.append(("2D dam break", dam, float("nan"), {}))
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


def _check(item):
    """(component, reference, scale) of a reference entry; the scale defaults to |reference|."""
    comp, ref = item[0], item[1]
    return comp, ref, (item[2] if len(item) > 2 else abs(ref))


def observed_order(errors, spacings):
    """log(e_k / e_k+1) / log(h_k / h_k+1) between consecutive spacings; None where the error
    changes sign or vanishes (no order to observe)."""
    out = []
    for (e1, h1), (e2, h2) in zip(zip(errors, spacings), zip(errors[1:], spacings[1:])):
        out.append(float(np.log(e1 / e2) / np.log(h1 / h2)) if e1 * e2 > 0 else None)
    return out


def run(out_dir, execute, quick=False, plots=True, numerics=None):
    rep = Report(out_dir, "Loads on solids against hydrostatics")
    rep.text(__doc__.split("\n\n", 1)[1])
    rows, bal_rows, results, balance = [], [], {}, {}
    plan = SPACINGS[2]["quick" if quick else "full"], SPACINGS[3]["quick" if quick else "full"]
    for k in range(max(len(p) for p in plan)):
        spacing = {d: p[k] for d, p in zip((2, 3), plan) if k < len(p)}
        for label, raw, depth, refs in cases(quick, numerics, spacing):
            dim = raw["particles"]["dim"]
            if dim not in spacing:
                continue
            l0 = spacing[dim]
            folder = os.path.join(out_dir, label.replace(" ", "_").replace(",", "") + f"_l0_{l0:g}")
            if "sphere" in refs:
                refs = {"sphere": [("Fz", RHO * G * _sphere(folder))]}
            scene = scene_from_dict(raw, os.path.join(folder, "scene.toml"))
            scene.name = label
            static = prescribed_loads(scene, depth) if depth == depth else {}
            sim, summ = simulated_loads(scene, os.path.join(folder, "run"), execute)
            res_h = f"l0 = {l0:g}" + (f", H/l0 = {depth / l0:.0f}" if depth == depth else "")
            for solid, checks in refs.items():
                for item in checks:
                    comp, ref, scale = _check(item)
                    a = static[solid][comp]
                    b, sd = sim[solid][comp]
                    results[(label, solid, comp, l0)] = {"reference": ref, "scale": scale, "prescribed": a,
                                                         "simulated": b, "std": sd, "status": summ["status"]}
                    rows.append([label, res_h, solid, comp, f"{ref:.5g}", f"{a:.5g}", f"{100 * (a - ref) / scale:+.2f}%",
                                 f"{b:.5g} ± {sd:.2g}", f"{100 * (b - ref) / scale:+.2f}%", summ["status"]])
            mom = summ.get("momentum") or {}
            balance[(label, l0)] = {"fraction": mom.get("fraction"), "max_fraction": mom.get("max_fraction"),
                                    "status": summ["status"]}
            bal_rows.append([label, res_h, f"{summ['simulated_time']:.3g} s",
                             _pct(mom.get("fraction")), _pct(mom.get("max_fraction")), summ["status"]])
    method = "the package default method" + (f" with [numerics] {numerics}" if numerics else "")
    rep.table("Loads against hydrostatics (N, N m; 2D per metre). Error: (value - reference) / scale, the scale "
              "|reference| or, for the walls' horizontal total, the weight. Simulated: mean ± std over the last "
              f"half of the run, {method} from rest (each row of forces.csv an interval's mean).",
              ["case", "resolution", "solid", "component", "reference", "prescribed p", "error",
               "simulated", "error", "status"], rows)
    rep.table("The fluid's momentum balance (summary.json's momentum): |P(T) - P(0) - M g T + J(T)| / (M g T), J the "
              "impulse of every solid, at the end and its largest over the output rows. Zero to round-off for a "
              "pressure force whose fluid pairs cancel; the default's corrected force leaves this residual.",
              ["case", "resolution", "T", "residual / (M g T)", "largest", "status"], bal_rows)
    conv = convergence(results)
    if conv:
        rep.table("Convergence: the simulated error at each spacing and the observed order between consecutive "
                  "spacings (none where the error changes sign).",
                  ["case", "solid", "component", "spacings", "errors", "observed order"], conv)
    rep.write()
    out = dict(results)
    out.update({("momentum",) + k: v for k, v in balance.items()})
    return rep, out


def _pct(v):
    return "—" if v is None else f"{100 * v:.3g}%"


def convergence(results):
    """Rows of the convergence table: every (case, solid, component) run at two spacings or more."""
    groups = {}
    for (label, solid, comp, l0), r in results.items():
        groups.setdefault((label, solid, comp), []).append((l0, (r["simulated"] - r["reference"]) / r["scale"]))
    rows = []
    for (label, solid, comp), pts in groups.items():
        if len(pts) < 2:
            continue
        pts.sort(reverse=True)
        hs, es = [h for h, _ in pts], [e for _, e in pts]
        orders = observed_order(es, hs)
        rows.append([label, solid, comp, " / ".join(f"{h:g}" for h in hs), " / ".join(f"{100 * e:+.2f}%" for e in es),
                     " / ".join("—" if o is None else f"{o:.2f}" for o in orders)])
    return rows


def headline(results):
    """The summary table's rows (:mod:`.summary`), at each case's finest spacing: every simulated
    load against hydrostatics (within 2%; the walls' totals within 0.5% of the weight), and the
    momentum balance (within 1% of M g T)."""
    finest = {}
    for key in results:
        if key[0] != "momentum":
            finest[key[:3]] = min(finest.get(key[:3], key[3]), key[3])
        else:
            finest[key[:2]] = min(finest.get(key[:2], key[2]), key[2])
    out = []
    for key, r in results.items():
        if key[0] == "momentum":
            _, label, l0 = key
            if l0 != finest[("momentum", label)] or r["fraction"] is None:
                continue
            out.append((f"momentum balance, {label}", f"|P(T) - P(0) - M g T + J| / (M g T), l0 = {l0:g}",
                        f"{100 * r['fraction']:.2f}%", "within 1%", r["fraction"] <= 0.01 and r["status"] == "completed"))
            continue
        label, solid, comp, l0 = key
        if l0 != finest[key[:3]]:
            continue
        err = (r["simulated"] - r["reference"]) / r["scale"]
        tol = 0.005 if solid == ALL else 0.02
        out.append((f"hydrostatics, {label}", f"{solid} {comp}, simulated from rest, l0 = {l0:g}", f"{100 * err:+.2f}%",
                    f"within {100 * tol:g}%", abs(err) <= tol and r["status"] == "completed"))
    return out
