"""Scene validation: every shipped scene loads; every class of bad input names its key."""

import numpy as np
import pytest
from helpers import cli

from taichi_mps.scene.catalog import scenes_dir
from taichi_mps.scene.schema import SceneError, load_scene
from taichi_mps.scene.build import build_particles

SCENES = sorted(scenes_dir().glob("*.toml"))


def test_there_are_shipped_scenes():
    names = {p.stem for p in SCENES}
    assert {"hydrostatic_2d", "hydrostatic_3d", "dam_break_2d", "lobovsky_2014", "dam_break_3d"} <= names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_shipped_scene_is_valid(path, f64):
    scene = load_scene(path)
    x, kind, v = build_particles(scene)
    assert len(x) > 100 and (kind == 0).sum() > 50
    assert scene.name == path.stem
    for p in scene.probe:
        assert p.name


BASE = """
[particles]
dim = 2
l0 = 0.05
[domain]
lo = [-0.5, -0.5]
hi = [1.5, 1.5]
[[fluid]]
lo = [0.0, 0.0]
hi = [0.5, 0.5]
[[wall]]
type = "tank"
lo = [0.0, 0.0]
hi = [1.0, 1.0]
"""

BAD = [
    ('[numerics]\nsource = "divergance"', 'numerics.source = "divergance": expected one of pnd, divergence, mixed'),
    ("[numerics]\nsourse = 'pnd'", "unknown key 'numerics.sourse'; did you mean 'source'?"),
    ("[numerics]\ndt = -1.0", "numerics.dt = -1.0: expected a number > 0.0"),
    ('[numerics]\ndt = "fast"', "numerics.dt = \"fast\": expected a number"),
    ("[numerics]\nbeta = 1.5", "numerics.beta = 1.5: expected a number > 0.0 and <= 1.0"),
    ("[numerics]\ncollision = 1", "numerics.collision = 1: expected true or false"),
    ("[run]\nend_time = nan", "run.end_time = nan: expected a finite number"),
    ("[physics]\ngravity = [0.0, -9.81, 0.0]", "physics.gravity = [0.0, -9.81, 0.0]: expected an array of 2 numbers"),
    ("[[probe]]\nname = 'p'\nkind = 'pressure'", "probe[0].position: required for a pressure probe"),
    ("[[probe]]\nname = 'p'\nkind = 'preasure'", "probe[0].kind = \"preasure\": expected one of pressure"),
    ("[[fluid]]\nlo = [0.6, 0.0]\nhi = [0.9, 0.4]\n[[fluid]]\nlo = [0.7, 0.0]\nhi = [0.8, 0.2]",
     "fluid[2] overlaps fluid[1]"),
    ("[[fluid]]\nlo = [0.9, 0.0]\nhi = [1.1, 0.4]", "fluid[1] (lo=[0.9, 0.0], hi=[1.1, 0.4]) overlaps wall[0]"),
    ("[[fluid]]\nlo = [0.6, 0.0]\nhi = [0.63, 0.4]", "fluid[1]: box lo=[0.6, 0.0], hi=[0.63, 0.4] is thinner"),
    ("[[fluid]]\nlo = [0.6, 0.0]\nhi = [0.72, 0.4]", "fluid[1]: size 0.12 along axis 0 is 2.4 particle spacings"),
    ("[[fluid]]\nlo = [0.6, 1.6]\nhi = [0.8, 1.8]", "fluid[1] has 16 particles outside the domain"),
    ('[numerics]\nmethod = "mps"', 'numerics.method = "mps": expected one of default, classical, iribe_nakaza_1'),
    ('[numerics]\nmethod = "classical"\nsource_gradient = "standard"',
     'numerics.source_gradient acts only with numerics.source = "divergence" or "mixed"'),
    ("[numerics]\nshifting = false\nshifting_max = 0.1", "numerics.shifting_max acts only with numerics.shifting = true"),
    ("[numerics]\nssor_omega = 1.5", 'numerics.ssor_omega acts only with numerics.preconditioner = "ssor"'),
    ('[numerics]\nsource = "divergence"\ngamma = 0.1', 'numerics.gamma acts only with numerics.source = "pnd" or "mixed"'),
]


def scene_file(tmp_path, text, name="x.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("extra, message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_scene_is_rejected_with_key_path(tmp_path, extra, message):
    path = scene_file(tmp_path, BASE + "\n" + extra + "\n")
    with pytest.raises(SceneError) as err:
        build_particles(load_scene(path))
    text = str(err.value)
    assert text.startswith(str(path) + ":"), text
    assert message in text, text


def test_jitter_moves_only_fluid_within_its_amplitude_and_is_set_by_the_seed(tmp_path):
    """particles.jitter: each fluid particle within jitter l0 of its site per axis, every axis
    moved, walls untouched, one arrangement per seed; 0 gives the lattice itself."""
    path = scene_file(tmp_path, BASE)
    x0, k0, _ = build_particles(load_scene(path))
    xa, ka, _ = build_particles(load_scene(path, ["particles.jitter=0.005", "particles.seed=3"]))
    xb, _, _ = build_particles(load_scene(path, ["particles.jitter=0.005", "particles.seed=3"]))
    xc, _, _ = build_particles(load_scene(path, ["particles.jitter=0.005", "particles.seed=4"]))
    fluid = k0 == 0
    assert np.array_equal(k0, ka) and np.array_equal(xa, xb)
    d = np.abs(xa - x0)
    assert np.all(d[fluid] <= 0.005 * 0.05 * (1 + 1e-12)) and np.all(d[fluid] > 0)
    assert d[fluid].max() > 0.9 * 0.005 * 0.05             # the draw spans the amplitude
    assert np.array_equal(xa[~fluid], x0[~fluid])
    assert not np.array_equal(xa, xc)
    assert np.array_equal(build_particles(load_scene(path, ["particles.seed=3"]))[0], x0)
    with pytest.raises(SceneError, match=r"particles\.jitter = 0\.5: expected a number >= 0\.0 and <= 0\.01"):
        load_scene(path, ["particles.jitter=0.5"])


def test_l0_must_be_positive(tmp_path):
    path = scene_file(tmp_path, BASE.replace("l0 = 0.05", "l0 = 0.0"))
    with pytest.raises(SceneError, match=r"particles\.l0 = 0\.0: expected a number > 0\.0"):
        load_scene(path)


def test_syntax_and_encoding_errors(tmp_path):
    with pytest.raises(SceneError, match="TOML syntax error"):
        load_scene(scene_file(tmp_path, "[particles\n"))
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe[particles]")
    with pytest.raises(SceneError, match="not UTF-8"):
        load_scene(p)
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.toml")


def test_overrides_are_validated_like_the_file(tmp_path):
    path = scene_file(tmp_path, BASE)
    s = load_scene(path, ["numerics.source=pnd", "numerics.gamma=0.3", "fluid.0.hi=[0.4, 0.4]"])
    assert s.numerics.source == "pnd" and s.numerics.gamma == 0.3 and s.fluid[0].hi == [0.4, 0.4]
    with pytest.raises(SceneError, match='numerics.source = "pndd": expected one of'):
        load_scene(path, ["numerics.source=pndd"])
    with pytest.raises(SceneError, match="unknown key 'numerics.gama'; did you mean 'gamma'"):
        load_scene(path, ["numerics.gama=0.1"])
    with pytest.raises(SceneError, match="expected KEY.PATH=VALUE"):
        load_scene(path, ["numerics.source"])


@pytest.mark.parametrize("extra, message", BAD[:3] + BAD[-4:-2], ids=lambda v: str(v)[:30])
def test_cli_exits_2_with_message_and_no_traceback(tmp_path, extra, message):
    path = scene_file(tmp_path, BASE + "\n" + extra + "\n")
    out = cli(str(path), "--no-render", "--out", str(tmp_path / "o"))
    assert out.returncode == 2, out.stderr
    assert message in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("args, message", [
    (["no_such_scene"], "no such file and no shipped scene"),
    (["hydrostatic_2d", "--set", "numerics.source=xyz"], "numerics.source"),
    (["hydrostatic_2d", "--end-time", "-1"], "expected a positive number"),
    (["hydrostatic_2d", "--precision", "f16"], "invalid choice"),
    (["validate", "gradient", "--realisations", "2"],
     "--realisations applies to lobovsky, spheric2 (and all), not to gradient"),
    (["validate", "lobovsky", "--realisations", "-1"], "--realisations -1: expected 0 or more"),
    (["validate", "hydrostatic", "--realisations", "1"], "--realisations applies to lobovsky, spheric2"),
])
def test_cli_bad_arguments_exit_2(tmp_path, args, message):
    out = cli(*args, "--out", str(tmp_path / "o"))
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr


def test_solver_combination_is_a_scene_error(tmp_path):
    """ssor/twolevel without stored pair weights: rejected with the scene checks (it used
    to pass them and die in the solver with a traceback and exit 1)."""
    path = scene_file(tmp_path, BASE + '\n[numerics]\npreconditioner = "ssor"\npair_weights = false\n')
    with pytest.raises(SceneError, match=r"x.toml: numerics.preconditioner = \"ssor\" needs numerics.pair_weights"):
        load_scene(path)
    r = cli("hydrostatic_2d", "--set", "numerics.preconditioner=twolevel", "--set", "numerics.pair_weights=false",
            "--no-render", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "numerics.preconditioner" in r.stderr and "pair_weights" in r.stderr
    assert not (tmp_path / "o").exists()


def test_resolved_defaults_follow_their_settings_through_with_():
    """gamma defaults after the source; a copy made by with_ re-resolves it, and keeps it
    where it was set."""
    from taichi_mps.solver.params import SolverParams

    p = SolverParams(dim=2, l0=0.01)
    assert p.gamma == 0.05
    assert p.with_(source="pnd").gamma == 0.2
    assert p.with_(cg_max_iter=10).with_(source="pnd").gamma == 0.2
    assert SolverParams(dim=2, l0=0.01, gamma=0.1).with_(source="pnd").gamma == 0.1


def test_method_preset_fills_what_the_scene_does_not_give(tmp_path, f64):
    """numerics.method sets a whole method; a key given in the file or by --set overrides it;
    the resolved configuration records both; SolverParams.for_method is the same method."""
    from taichi_mps.scene.build import solver_params
    from taichi_mps.solver.methods import method_settings
    from taichi_mps.solver.params import SolverParams

    path = scene_file(tmp_path, BASE + '\n[numerics]\nmethod = "classical"\nrestitution = 0.5\n')
    sc = load_scene(path, ["numerics.dt=2e-3"])
    preset = method_settings("classical")
    for key, value in preset.items():
        if key != "restitution":
            assert getattr(sc.numerics, key) == value, key
    assert (sc.numerics.method, sc.numerics.restitution, sc.numerics.dt) == ("classical", 0.5, 2e-3)
    p = solver_params(sc)
    assert p == SolverParams.for_method("classical", 2, 0.05, restitution=0.5, dt=2e-3)
    assert p != SolverParams(dim=2, l0=0.05, restitution=0.5, dt=2e-3)
    plain = load_scene(scene_file(tmp_path, BASE, "plain.toml"))
    assert plain.numerics.method == "default" and solver_params(plain) == SolverParams(dim=2, l0=0.05)


def test_a_preset_is_not_a_label():
    """A method name passed to SolverParams without its settings is refused."""
    from taichi_mps.errors import SettingError
    from taichi_mps.solver.params import SolverParams

    with pytest.raises(SettingError, match=r'numerics.method = "classical" is applied by SolverParams.for_method'):
        SolverParams(dim=2, l0=0.01, method="classical")
    assert SolverParams.for_method("iribe_nakaza_3", 2, 0.01).method == "iribe_nakaza_3"


def test_every_preset_is_valid_and_sets_no_key_that_cannot_act():
    """Each preset's keys are declared [numerics] keys within their ranges, and none of them
    is one that cannot act under the preset's own values."""
    from taichi_mps.solver.methods import METHODS, method_settings
    from taichi_mps.solver.params import SolverParams
    from taichi_mps.solver.settings import Numerics, check_given

    for name in METHODS:
        p = SolverParams.for_method(name, 2, 0.01)
        n = Numerics(**{**method_settings(name), "method": name})
        check_given(n, set(method_settings(name)))
        assert p.method == name


@pytest.mark.parametrize("method", ["default", "classical", "iribe_nakaza_1"])
def test_a_resolved_configuration_reloads_as_it_is(tmp_path, method):
    """summary.json's resolved configuration (every key given) is a scene that loads to the
    same settings: a key at the value its method gives it is not refused as one that cannot act."""
    from taichi_mps.scene.schema import scene_from_dict, scene_to_dict

    sc = load_scene(scene_file(tmp_path, BASE), [f"numerics.method={method}"])
    again = scene_from_dict(scene_to_dict(sc), "summary.json")
    assert again.numerics == sc.numerics
