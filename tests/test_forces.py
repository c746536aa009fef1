"""Loads on named solids: the pair-force reaction against hydrostatics with the exact field
p = rho g (H - z) prescribed (the discretisation alone), momentum exchanged equal and
opposite, and a run's forces.csv / summary.json / plots."""
import math

import numpy as np
import pytest
from helpers import cli, lattice, moment_matrix, pressured_sim, summary

from taichi_mps.io import forces_csv
from taichi_mps.validate import forces as vf


def _case(label, quick=True):
    return next(c for c in vf.cases(quick) if c[0] == label)


def test_cases_take_another_method_and_keep_their_dt():
    """validate forces' cases with further [numerics] values (validate forces --set): every
    case's scene carries them and keeps its own dt; without them, dt alone (the default method)."""
    from taichi_mps.scene.schema import scene_from_dict

    plain, other = vf.cases(True), vf.cases(True, {"collision_ratio": 0.5, "dt": 1.0})
    assert [c[0] for c in plain] == [c[0] for c in other]
    for (label, raw, _, _), (_, raw_x, _, _) in zip(plain, other):
        assert list(raw["numerics"]) == ["dt"], label
        assert raw_x["numerics"] == {"collision_ratio": 0.5, "dt": raw["numerics"]["dt"]}, label
        sc = scene_from_dict(raw_x, "case.toml")
        assert sc.numerics.collision_ratio == 0.5 and sc.numerics.dt == raw["numerics"]["dt"]


@pytest.mark.parametrize("dim", [2, 3])
def test_side_wall_force_and_moment_of_prescribed_hydrostatics(precision, dim):
    """1/2 rho g H^2 (x width) and rho g H^3 / 6 on a wall that owns its corners, within 0.5% at
    H/l0 = 10 (2D), 8 (3D); so is the walls' total vertical reaction against the water's weight."""
    label, raw, depth, refs = _case(f"{dim}D tank walls")
    from taichi_mps.scene.schema import scene_from_dict

    loads = vf.prescribed_loads(scene_from_dict(raw, "tank.toml"), depth)
    tol = 5e-3 if precision == "f64" else 6e-3
    for solid, checks in refs.items():
        for item in checks:
            comp, ref, scale = vf._check(item)
            assert abs(loads[solid][comp] - ref) <= tol * scale, (solid, comp)
    # the two side walls: equal and opposite
    assert loads["left"]["Fx"] == pytest.approx(-loads["right"]["Fx"], rel=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_buoyancy_of_a_submerged_box_with_prescribed_hydrostatics(precision, dim):
    label, raw, depth, refs = _case(f"{dim}D buoyancy, box")
    from taichi_mps.scene.schema import scene_from_dict

    loads = vf.prescribed_loads(scene_from_dict(raw, "box.toml"), depth)
    (comp, ref), = refs["block"]
    assert loads["block"][comp] == pytest.approx(ref, rel=1e-3 if precision == "f64" else 2e-3)
    # a box in a linear pressure field feels no horizontal force (to round-off)
    assert abs(loads["block"]["Fx"]) < (1e-6 if precision == "f64" else 1e-5) * ref


def test_buoyancy_of_a_submerged_sphere_mesh(f64, tmp_path):
    """rho g V of a fixed sphere (a mesh, 9.6 spacings across at l0 = 0.0125), V the volume
    the fluid sees -- the lattice sites the sphere takes, N l0^3 -- to 0.5%; that volume is the
    mesh's own to one site (the sampler's volume match: 4.5% over without it)."""
    from taichi_mps.scene.build import build
    from taichi_mps.scene.schema import scene_from_dict

    label, raw, depth, _ = _case("3D buoyancy, sphere", quick=False)
    vol = vf._sphere(str(tmp_path))
    l0 = raw["particles"]["l0"]
    scene = scene_from_dict(raw, str(tmp_path / "s.toml"))
    (carved, mesh), = build(scene).volumes.values()
    assert mesh == pytest.approx(vol, rel=1e-6)  # the STL stores float32 vertices
    assert abs(carved - vol) <= 0.5 * l0 ** 3
    loads = vf.prescribed_loads(scene, depth)
    assert loads["sphere"]["Fz"] == pytest.approx(vf.RHO * vf.G * carved, rel=5e-3)


def test_forces_csv_summary_and_plots_of_a_run(tmp_path):
    """A named solid's loads are written every output interval and summarised; a settled
    tank's side wall carries 1/2 rho g H^2 within 5% at H/l0 = 10; the momentum balance is
    in summary.json."""
    label, raw, depth, refs = _case("2D tank walls")
    text = _toml(dict(raw, run={"end_time": 1.0, "output_interval": 0.05}))
    scene = tmp_path / "tank.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    r = cli(str(scene), "--out", str(out), "--no-render", "--quiet")
    assert r.returncode == 0, r.stderr
    data = forces_csv.read(out / "forces.csv")
    assert set(data) == {"left", "right", "floor"}
    head = (out / "forces.csv").read_text().splitlines()[0]
    assert head == "t,name,Fx,Fy,Mz"
    left = data["left"]
    # one row per interval, at its end: the interval's mean load
    assert len(left["t"]) == 20 and left["t"][0] == pytest.approx(0.05)
    late = np.array(left["t"]) >= 0.5
    assert np.mean(np.array(left["Fx"])[late]) == pytest.approx(-0.5 * 1000 * 9.81 * depth ** 2, rel=0.05)
    s = summary(out)["forces"]
    assert s["left"]["moment_about"] == [0.0, 0.0]
    assert s["left"]["final"]["Fx"] == left["Fx"][-1]
    assert abs(s["left"]["peak"]["Fx"]) == max(abs(v) for v in left["Fx"])
    assert (out / "plots" / "forces_left.png").is_file()
    bal = summary(out)["momentum"]
    assert bal["t"] == pytest.approx(1.0) and len(bal["residual"]) == 2
    # every wall is named here: the rows' mean loads times their intervals add up to the
    # impulse of the balance
    booked = sum(0.05 * np.array(cols["Fy"]).sum() for cols in data.values())
    assert booked == pytest.approx(bal["solids_impulse"][1], rel=1e-9)
    assert bal["residual"][1] == pytest.approx(bal["change"][1] - bal["gravity_impulse"][1] + booked, rel=1e-9)


def _toml(raw, prefix=""):
    """A minimal TOML writer for the nested dicts of the validation cases."""
    lines, tables = [], []
    for k, v in raw.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                tables.append(("[" + k + "]", item))
        else:
            lines.append(f"{k} = {_val(v)}")
    for k, v in tables:
        name = k[1:-1] if k.startswith("[") else k
        lines.append(f"[[{name}]]" if k.startswith("[") else f"[{name}]")
        lines += [f"{kk} = {_val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _val(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def test_moment_about_needs_a_name_and_names_are_unique():
    from taichi_mps.errors import SceneError
    from taichi_mps.scene.schema import scene_from_dict

    label, raw, depth, refs = _case("2D tank walls")
    bad = dict(raw, wall=[dict(w) for w in raw["wall"]])
    bad["wall"][2]["name"] = "left"
    with pytest.raises(SceneError, match=r'wall\[2\].name = "left": expected a name not used by another wall'):
        scene_from_dict(bad, "t.toml")
    bad["wall"][2] = {k: v for k, v in bad["wall"][2].items() if k != "name"}
    bad["wall"][2]["moment_about"] = [0.0, 0.0]
    with pytest.raises(SceneError, match=r"wall\[2\].moment_about: only a named wall"):
        scene_from_dict(bad, "t.toml")
    assert not math.isnan(depth)


@pytest.mark.parametrize("dim", [2, 3])
def test_wall_forces_against_brute_force(dim, f64):
    """Every wall particle's pressure force (solver/reaction.py) against an independent
    all-pairs numpy sum, f_j = l0^d/n0 sum_i (p_i + p_j) M_i r_ij w_ij / |r_ij|^2 (the pair part
    of fluid i's gradient), on a jittered fluid block over a wall, random pressures and random
    free-surface flags: M_i = (C_i/n0)^-1 where the guard admits it, else d I."""
    from taichi_mps.mps.weights import lattice_constants
    from taichi_mps.solver.params import SolverParams
    from taichi_mps.state import FLUID, WALL

    l0, rng = 0.1, np.random.default_rng(7 + dim)
    side = 8 if dim == 2 else 5
    g = lattice(dim, side) * l0
    fluid = g + rng.uniform(-0.15, 0.15, g.shape) * l0
    fluid[:, -1] += l0
    wall = g[g[:, -1] == 0] if dim == 2 else g[g[:, -1] < 0.5 * l0]
    x = np.vstack([fluid, wall])
    kind = np.concatenate([np.full(len(fluid), FLUID), np.full(len(wall), WALL)])
    p = SolverParams(dim=dim, l0=l0, nu=0.0)
    pv = rng.uniform(0.0, 1000.0, len(x))
    flags = (rng.uniform(size=len(x)) < 0.5) & (kind == FLUID)
    sim = pressured_sim(x, kind, p, pv, flags, loads=True)
    got = sim.wall_forces()[:len(x)]
    sim.release()

    re = p.re_grad
    n0 = lattice_constants(dim, l0, re).n0
    ref = np.zeros_like(x)
    for i in np.flatnonzero(kind == FLUID):
        nb, wr, C = moment_matrix(x, i, re)
        C = C / n0
        ok = np.linalg.det(C) / (np.trace(C) / dim) ** dim > p.guard
        M = np.linalg.inv(C) if ok else dim * np.eye(dim)
        for j, w_ in zip(nb, wr):
            if kind[j] == WALL:
                ref[j] += l0 ** dim / n0 * (pv[i] + pv[j]) * w_ * (M @ (x[j] - x[i]))
    scale = np.abs(ref).max()
    assert scale > 0
    np.testing.assert_allclose(got, ref, atol=1e-10 * scale)


def test_observed_order_and_the_convergence_rows():
    """The observed order between consecutive spacings, log(e1/e2)/log(h1/h2): 2 for an error
    quartering as h halves, none where the error changes sign; the convergence table groups
    the runs of one case, solid and component by spacing, coarsest first."""
    assert vf.observed_order([0.04, 0.01, 0.0025], [0.02, 0.01, 0.005]) == pytest.approx([2.0, 2.0])
    assert vf.observed_order([0.09, -0.05], [0.01, 0.005]) == [None]
    res = {("c", "s", "Fy", h): {"simulated": 1.0 + e, "reference": 1.0, "scale": 1.0, "status": "completed"}
           for h, e in ((0.005, 0.01), (0.02, 0.16), (0.01, 0.04))}
    (row,) = vf.convergence(res)
    assert row[3] == "0.02 / 0.01 / 0.005" and row[4] == "+16.00% / +4.00% / +1.00%" and row[5] == "2.00 / 2.00"
    head = vf.headline(dict(res, **{}))
    assert len(head) == 1 and "l0 = 0.005" in head[0][1] and head[0][4]
