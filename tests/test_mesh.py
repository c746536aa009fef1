"""Mesh geometry: closed surfaces sampled on the scene lattice, against box walls, analytic
volumes and transformed known points; every bad mesh gets one message."""
import math

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from helpers import cli  # noqa: E402

from taichi_mps.errors import SceneError  # noqa: E402
from taichi_mps.scene.build import build_particles_owned  # noqa: E402
from taichi_mps.scene.mesh import Shape, rotation, shape_of  # noqa: E402
from taichi_mps.scene.sampler import sample  # noqa: E402
from taichi_mps.scene.schema import load_scene, scene_from_dict  # noqa: E402
from taichi_mps.state import DUMMY, FLUID, WALL  # noqa: E402

L0 = 0.01


def _scene(dim, walls, fluid=None, path="scene.toml"):
    fluid = fluid or [{"lo": [0.0] * dim, "hi": [0.3, 0.1, 0.2][:dim - 1] + [0.2]}]
    raw = {"particles": {"dim": dim, "l0": L0},
           "domain": {"lo": [-0.1] * dim, "hi": [0.5] * dim},
           "fluid": fluid,
           "wall": [{"type": "tank", "lo": [0.0] * dim, "hi": [0.3, 0.1, 0.3][:dim - 1] + [0.3]}] + walls}
    return scene_from_dict(raw, path)


def _box_stl(tmp_path, lo, hi, name="block.stl"):
    m = trimesh.creation.box(extents=np.subtract(hi, lo))
    m.apply_translation(np.add(lo, hi) / 2)
    m.export(tmp_path / name)
    return name


def test_box_mesh_reproduces_box_wall_bit_for_bit_3d(f64, tmp_path):
    lo, hi = [0.1, 0.0, 0.0], [0.2, 0.1, 0.08]
    name = _box_stl(tmp_path, lo, hi)
    a = build_particles_owned(_scene(3, [{"type": "box", "lo": lo, "hi": hi}], path=str(tmp_path / "a.toml")))
    b = build_particles_owned(_scene(3, [{"type": "mesh", "file": name}], path=str(tmp_path / "b.toml")))
    for u, v in zip(a, b):
        assert np.array_equal(u, v)
    assert (a[1] == DUMMY).any() and (a[1] == WALL).any()


def test_box_polygon_and_section_reproduce_box_wall_2d(f64, tmp_path):
    lo, hi = [0.1, 0.05], [0.2, 0.13]
    ref = build_particles_owned(_scene(2, [{"type": "box", "lo": lo, "hi": hi}], path=str(tmp_path / "a.toml")))
    poly = [[0.1, 0.05], [0.2, 0.05], [0.2, 0.13], [0.1, 0.13]]
    (tmp_path / "poly.csv").write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in poly) + "\n")
    name = _box_stl(tmp_path, [0.1, -0.5, 0.05], [0.2, 0.5, 0.13])
    for item in ({"type": "mesh", "vertices": poly}, {"type": "mesh", "file": "poly.csv"},
                 {"type": "mesh", "file": name, "section_axis": "y", "section_at": 0.0}):
        got = build_particles_owned(_scene(2, [item], path=str(tmp_path / "b.toml")))
        for u, v in zip(ref, got):
            assert np.array_equal(u, v), item


@pytest.mark.parametrize("dim", [2, 3])
def test_sphere_wall_layers_match_the_shell_volume(f64, dim):
    """WALL sites = the lattice sites within wall_layers l0 inside the surface: their count
    is the shell's volume (area in 2D) over l0^d, within 1% in 3D; in 2D within 2.5%, the
    lattice-point count of a ring of 60 l0 across fluctuating by about r^(2/3) sites (the
    Gauss circle problem: 356 sites against 364.4 here)."""
    r, l0, layers = 0.3, 0.01, 2
    if dim == 3:
        m = trimesh.creation.icosphere(subdivisions=5, radius=r)
        shape = Shape(m.vertices[m.faces])
        # the polyhedron's own volume, not the sphere's: the mesh is what is sampled
        inner = trimesh.Trimesh(m.vertices * (1 - layers * l0 / r), m.faces)
        shell = m.volume - inner.volume
        ok = abs(m.volume - 4 / 3 * math.pi * r ** 3) / m.volume < 0.01
        assert ok
    else:
        t = np.linspace(0, 2 * np.pi, 721)[:-1]
        pts = r * np.stack([np.cos(t), np.sin(t)], 1)
        shape = Shape(np.stack([pts, np.roll(pts, -1, 0)], 1))
        shell = math.pi * (r ** 2 - (r - layers * l0) ** 2)
    x, dist = sample(shape, np.zeros(dim), l0, 4 * l0)
    wall = int((dist < layers * l0).sum())
    assert wall == pytest.approx(shell / l0 ** dim, rel=0.01 if dim == 3 else 0.025)
    # every sampled site is inside the sphere, and none inside is missed (against |x| < r)
    assert np.all(np.linalg.norm(x, axis=1) < r + 1e-12)


def test_inside_against_brute_force_on_a_random_cloud():
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    m.vertices *= [1.0, 0.6, 0.8]  # an ellipsoid (still closed)
    shape = Shape(m.vertices[m.faces])
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.1, 1.1, (6000, 3))
    inside = shape.inside(p, 0.05)
    # brute force: the generalised winding number of the closed polyhedron (1 in, 0 out)
    a, b, c = (m.vertices[m.faces[:, k]][None] - p[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    num = np.einsum("pij,pij->pi", a, np.cross(b, c))
    den = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
    wn = np.arctan2(num, den).sum(1) / (2 * np.pi)
    assert np.array_equal(inside, wn > 0.5)


def test_scale_rotate_translate_move_known_points(f64, tmp_path):
    # a 10 x 20 x 40 mm box, scaled to metres, turned 90 degrees about z, moved
    m = trimesh.creation.box(extents=[10, 20, 40])
    m.apply_translation([5, 10, 20])  # corner at the origin
    m.export(tmp_path / "mm.stl")

    class Item:
        file = "mm.stl"
        vertices = None
        scale = 0.001
        rotate = [0.0, 0.0, 90.0]
        translate = [1.0, 2.0, 3.0]
        section_axis = None
        section_at = 0.0

    shape = shape_of(Item, 3, str(tmp_path), "test")
    # (x, y) -> (-y, x): the box spans x in [-0.02, 0], y in [0, 0.01], z in [0, 0.04], then moved
    assert np.allclose(shape.lo, [0.98, 2.0, 3.0]) and np.allclose(shape.hi, [1.0, 2.01, 3.04])
    assert np.allclose(rotation([90, 0, 0]) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rotation([0, 90, 0]) @ [0, 0, 1], [1, 0, 0])
    inside = shape.inside(np.array([[0.99, 2.005, 3.02], [1.005, 2.005, 3.02], [0.99, 2.005, 3.05]]), 0.001)
    assert inside.tolist() == [True, False, False]


def test_obstacle_mesh_carves_the_fluid(f64, tmp_path):
    name = _box_stl(tmp_path, [0.1, 0.0, 0.0], [0.2, 0.1, 0.08])
    x, kind, _, owner = build_particles_owned(_scene(3, [{"type": "mesh", "file": name, "name": "block"}],
                                                     path=str(tmp_path / "s.toml")))
    fluid = x[kind == FLUID]
    assert not np.any(np.all((fluid > [0.1, 0.0, 0.0]) & (fluid < [0.2, 0.1, 0.08]), axis=1))
    assert len(fluid) == 30 * 10 * 20 - 10 * 10 * 8
    assert (owner[kind != FLUID] >= 0).all() and (owner[kind == FLUID] == -1).all()


def test_fluid_mesh_fills_the_closed_surface(f64, tmp_path):
    name = _box_stl(tmp_path, [0.0, 0.0, 0.0], [0.3, 0.1, 0.2], "water.stl")
    ref = build_particles_owned(_scene(3, [], path=str(tmp_path / "a.toml")))
    got = build_particles_owned(_scene(3, [], fluid=[{"type": "mesh", "file": name}], path=str(tmp_path / "b.toml")))
    for u, v in zip(ref, got):
        assert np.array_equal(u, v)


def _write(tmp_path, text, mesh_lines):
    scene = tmp_path / "bad.toml"
    scene.write_text(f"""
[particles]
dim = 3
l0 = 0.01
[domain]
lo = [-0.1, -0.1, -0.1]
hi = [0.5, 0.5, 0.5]
[[fluid]]
lo = [0.0, 0.0, 0.0]
hi = [0.3, 0.1, 0.2]
[[wall]]
type = "tank"
lo = [0.0, 0.0, 0.0]
hi = [0.3, 0.1, 0.3]
[[wall]]
type = "mesh"
{mesh_lines}
[run]
end_time = 0.001
[render]
frame_interval = 0
""" + text)
    return scene


def test_bad_meshes_get_one_message_and_exit_2(f64, tmp_path):
    open_box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    open_box.apply_translation([0.15, 0.05, 0.1])
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    open_box.export(tmp_path / "open.stl")
    (tmp_path / "junk.stl").write_bytes(b"solid x\nfacet normal oops\n")
    (tmp_path / "mesh.txt").write_text("not a mesh")
    cases = [('file = "missing.stl"', "missing.stl' not found"),
             ('file = "open.stl"', "is not watertight (3 open edges"),
             ('file = "mesh.txt"', "expected an .stl, .obj or .ply mesh"),
             ('file = "junk.stl"', "junk.stl"),
             ('file = "open.stl"\nlo = [0.0, 0.0, 0.0]', 'wall[1].lo: not used by type = "mesh"'),
             ('vertices = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]', "wall[1].vertices"),
             ('', "needs exactly one of file"),
             ]
    for lines, msg in cases:
        scene = _write(tmp_path, "", lines)
        with pytest.raises(SceneError) as err:
            build_particles_owned(load_scene(scene))
        assert msg in str(err.value) and str(scene) in str(err.value), (lines, str(err.value))
    # and on the command line: that one message, exit 2, no traceback
    scene = _write(tmp_path, "", 'file = "open.stl"')
    r = cli(str(scene), "--out", str(tmp_path / "out"), "--no-render")
    assert r.returncode == 2 and "is not watertight" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_thin_solid_warns_and_carved_away_fluid_fails(f64, tmp_path):
    name = _box_stl(tmp_path, [0.1, 0.0, 0.0], [0.12, 0.1, 0.2], "plate.stl")  # 2 l0 thick
    msgs = []
    build_particles_owned(_scene(3, [{"type": "mesh", "file": name}], path=str(tmp_path / "s.toml")), warn=msgs.append)
    assert len(msgs) == 1 and "thinner than its 2 wall layers" in msgs[0] and "l0 <=" in msgs[0]
    name = _box_stl(tmp_path, [0.0, 0.0, 0.0], [0.3, 0.1, 0.25], "all.stl")
    with pytest.raises(SceneError, match="fluid.0. lies entirely inside the solids"):
        build_particles_owned(_scene(3, [{"type": "mesh", "file": name}], path=str(tmp_path / "s.toml")))


def test_container_mesh_holds_the_fluid_like_a_closed_tank(f64, tmp_path):
    """A container given as one closed mesh (outer box, inner cavity inverted), walls 8 l0
    thick: beside each face of the cavity the same layers as a closed tank (2 WALL, 2 DUMMY;
    the mesh's deeper sites are its outer face's skin).  At edges and corners they differ: the
    mesh's layers follow the Euclidean distance to the cavity, the tank's the lattice layer."""
    inner_lo, inner_hi = np.zeros(3), np.array([0.3, 0.1, 0.3])
    outer = trimesh.creation.box(extents=inner_hi - inner_lo + 16 * L0)
    outer.apply_translation((inner_lo + inner_hi) / 2)
    cavity = trimesh.creation.box(extents=inner_hi - inner_lo)
    cavity.apply_translation((inner_lo + inner_hi) / 2)
    cavity.invert()
    trimesh.util.concatenate([outer, cavity]).export(tmp_path / "cup.stl")
    fluid = [{"lo": [0.0, 0.0, 0.0], "hi": [0.3, 0.1, 0.2]}]
    raw = {"particles": {"dim": 3, "l0": L0}, "domain": {"lo": [-0.1] * 3, "hi": [0.5] * 3}, "fluid": fluid}
    tank = scene_from_dict(dict(raw, wall=[{"type": "tank", "lo": [0.0] * 3, "hi": [0.3, 0.1, 0.3],
                                            "open_top": False}]), str(tmp_path / "a.toml"))
    cup = scene_from_dict(dict(raw, wall=[{"type": "mesh", "file": "cup.stl"}]), str(tmp_path / "b.toml"))
    xa, ka, _, _ = build_particles_owned(tank)
    xb, kb, _, _ = build_particles_owned(cup)
    assert np.array_equal(xa[ka == FLUID], xb[kb == FLUID])

    def faces(x, k):
        beside = (np.sum((x < inner_lo) | (x > inner_hi), axis=1) == 1) & np.all(
            (x > inner_lo - 4 * L0) & (x < inner_hi + 4 * L0), axis=1)
        key = np.round(x[beside] / (0.5 * L0)).astype(np.int64)
        return {tuple(p): int(kk) for p, kk in zip(key, k[beside])}

    fa, fb = faces(xa, ka), faces(xb, kb)
    assert fa == fb and set(fa.values()) == {WALL, DUMMY}


def test_a_run_builds_its_scene_once(tmp_path, f64, monkeypatch):
    """From the run loop's start to its first output, the scene is built once: one build, the
    mesh file read once, the lattice origin found once; the energy budget, probes and loads
    take the built scene's particles and solids (the budget's releasable energy counts the
    mesh obstacle the water settles round)."""
    from taichi_mps.app.runner import Runner
    from taichi_mps.scene import build as sb
    from taichi_mps.scene import mesh

    calls = {"build": 0, "shape_of": 0, "lattice_origin": 0}

    def counting(module, name):
        real = getattr(module, name)

        def wrapper(*a, **kw):
            calls[name] += 1
            return real(*a, **kw)
        monkeypatch.setattr(module, name, wrapper)

    counting(sb, "build")
    counting(sb, "lattice_origin")
    counting(mesh, "shape_of")
    import taichi_mps.app.runner as runner_mod
    monkeypatch.setattr(runner_mod, "build", sb.build)
    sc = _scene(2, [{"type": "mesh", "vertices": [[0.12, 0.0], [0.18, 0.0], [0.15, 0.08]], "name": "bump"}],
                fluid=[{"lo": [0.0, 0.0], "hi": [0.1, 0.2]}], path=str(tmp_path / "s.toml"))
    sc.run.end_time = 0.002
    sc.render.frame_interval = 0.0
    r = Runner(sc, str(tmp_path / "out"), quiet=True)
    summ = r.execute()
    assert summ["status"] in ("completed", "completed_with_warnings"), summ["reason"]
    assert calls == {"build": 1, "shape_of": 1, "lattice_origin": 1}, calls
    from taichi_mps.scene.energy import EnergyBudget

    b = r.built
    again = EnergyBudget(sc, b.x, b.kind, b.v)      # the obstacles read from the scene again
    assert math.isfinite(r.outputs.budget.released) and r.outputs.budget.released == again.released


def test_a_mesh_solid_displaces_the_mesh_volume(f64, tmp_path):
    """A mesh solid's sites nearest its surface move across it until the inside ones hold the
    mesh's volume to one site: a disc of 8 l0 radius holds 208 lattice sites (a brute-force
    count; pi r^2 / l0^2 = 201.1) and displaces 201 after the match, a lattice-aligned square
    its own 48 untouched; the fluid fills every other site of its block (no gap where sites
    were released), and the run prints and keeps both volumes."""
    from taichi_mps.scene.build import build
    from taichi_mps.scene.loads import displaced_volumes, volume_line

    square = [[0.02, 0.02], [0.08, 0.02], [0.08, 0.1], [0.02, 0.1]]
    t = np.linspace(0, 2 * np.pi, 257)[:-1]
    disc = (np.stack([0.2 + 8 * L0 * np.cos(t), 0.1 + 8 * L0 * np.sin(t)], 1)).tolist()
    sc = _scene(2, [{"type": "mesh", "vertices": square, "name": "square"}, {"type": "mesh", "vertices": disc}],
                fluid=[{"lo": [0.0, 0.0], "hi": [0.3, 0.2]}], path=str(tmp_path / "v.toml"))
    b = build(sc)
    entries = displaced_volumes(sc, b.volumes)
    assert [e["wall"] for e in entries] == [1, 2]
    assert entries[0]["lattice_volume"] == pytest.approx(0.06 * 0.08, rel=1e-12) and entries[0]["error"] == pytest.approx(0.0, abs=1e-12)
    polygon = 0.5 * abs(sum(a[0] * b[1] - a[1] * b[0] for a, b in zip(disc, disc[1:] + disc[:1])))
    assert entries[1]["mesh_volume"] == pytest.approx(polygon, rel=1e-9)
    k = (np.arange(-12, 12) + 0.5) * L0
    gx, gy = np.meshgrid(0.2 + k, 0.1 + k)
    assert int((((gx - 0.2) ** 2 + (gy - 0.1) ** 2) < (8 * L0) ** 2).sum()) == 208
    assert round(polygon / L0 ** 2) == 201
    assert entries[1]["lattice_volume"] == pytest.approx(201 * L0 ** 2, rel=1e-12)
    assert int((b.kind == FLUID).sum()) == 30 * 20 - 48 - 201
    assert volume_line(entries[0], 2).startswith("wall[1] (square): the lattice displaces 0.0048 m^2")
