"""Prescribed rigid motion of solids: the kinematics against their own derivatives, the device
placement against numpy, Galilean invariance of the whole step, the work booked, the leak
check in the moving frame, resume, and the scene's refusals."""
import os

import numpy as np
import pytest

from helpers import tank_2d, tank_3d
from taichi_mps.errors import SceneError
from taichi_mps.scene.build import build
from taichi_mps.scene.schema import load_scene
from taichi_mps.solver.motion import SineMotion, TableMotion
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import DUMMY, FLUID, REMOVED, WALL


def _sine(dim):
    pivot = [0.15, 0.1] if dim == 2 else [0.15, 0.15, 0.1]
    amp = [0.01, -0.004] if dim == 2 else [0.01, -0.004, 0.003]
    return SineMotion(dim, amp, 5.0, pivot, [1.0, 2.0, 0.5], 0.8, 30.0, 0.5)


@pytest.mark.parametrize("dim", [2, 3])
def test_sine_velocities_are_the_derivatives_of_the_positions(dim):
    m = _sine(dim)
    pts = np.random.default_rng(1).uniform(-0.2, 0.5, (20, dim))
    h = 1e-6
    for t in (0.0, 0.1, 0.37, 0.5, 0.93, 2.2):   # inside the ramp, at its end, after it
        x, u = m.place(pts, t)
        xp, _ = m.place(pts, t + h)
        xm, _ = m.place(pts, max(t - h, 0.0))
        fd = (xp - xm) / (t + h - max(t - h, 0.0))
        assert np.abs(u - fd).max() <= 1e-6 * max(1.0, np.abs(u).max())
    # the ramp starts from rest at the built pose
    x0, u0 = m.place(pts, 0.0)
    assert np.abs(x0 - pts).max() <= 1e-15 and np.abs(u0).max() == 0.0
    # rigid: distances between points are kept
    x, _ = m.place(pts, 1.3)
    d0 = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert np.abs(np.linalg.norm(x[:, None] - x[None], axis=2) - d0).max() <= 1e-13


def test_table_passes_through_its_samples_with_continuous_velocity():
    t = np.array([0.0, 0.2, 0.5, 0.6, 1.0, 1.4])
    disp = np.column_stack([np.sin(3 * t), 0.1 * t ** 2])
    angle = 10 * np.cos(2 * t)
    m = TableMotion(2, t, disp, angle, [0.0, 0.0], None)
    for k, tk in enumerate(t):
        val, _ = m.sample(tk)
        assert np.allclose(val, [disp[k, 0], disp[k, 1], np.radians(angle[k])], atol=1e-14)
    for tk in t[1:-1]:   # the rate's left and right limits meet at every inner sample
        left, right = m.sample(tk - 1e-9)[1], m.sample(tk + 1e-9)[1]
        assert np.abs(left - right).max() <= 1e-6
    # the rate is the derivative of the value
    for tq in (0.05, 0.33, 0.55, 0.8, 1.2):
        fd = (m.sample(tq + 1e-7)[0] - m.sample(tq - 1e-7)[0]) / 2e-7
        assert np.abs(m.sample(tq)[1] - fd).max() <= 1e-6
    # a linear table is a uniform motion, exactly
    lin = TableMotion(2, t, np.column_stack([0.3 * t, -0.1 * t]), np.zeros_like(t), [0.0, 0.0], None)
    for tq in (0.0, 0.1, 0.55, 1.4):
        val, rate = lin.sample(tq)
        assert np.allclose(val[:2], [0.3 * tq, -0.1 * tq], atol=1e-15)
        assert np.allclose(rate[:2], [0.3, -0.1], atol=1e-13)


def _solid_ids(kind):
    return np.flatnonzero((kind == WALL) | (kind == DUMMY))


@pytest.mark.parametrize("dim", [2, 3])
def test_moving_walls_are_placed_and_carry_the_motion_velocity(dim, precision):
    x, kind, p, lo, hi = (tank_2d if dim == 2 else tank_3d)(**({"l0": 0.025} if dim == 2 else {"l0": 0.05}))
    lo = [c - 0.1 for c in lo]
    hi = [c + 0.1 for c in hi]
    ids = _solid_ids(kind)
    m = _sine(dim)
    sim = Simulation(x, kind, p, lo, hi, loads=True, moving=[(ids, m)])
    for _ in range(5):
        sim.step(dt=1e-3)
    got = sim.to_numpy()
    want_x, want_u = m.place(x[ids], sim.time)
    tol = 1e-12 if precision == "f64" else 2e-6
    assert np.abs(got["x"][ids] - want_x).max() <= tol
    assert np.abs(got["v"][ids] - want_u).max() <= tol * 10
    assert np.abs(want_u).max() > 1e-4   # it moves


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_uniform_translation_changes_nothing(dim, f64):
    """Galilean invariance: a tank and its water moving together at a constant velocity give
    the fixed tank's flow, shifted by V t: every term reads relative velocities but shifting,
    whose strength is Lind's A l0 |u| dt (the world-frame speed), so it is off here."""
    l0 = 0.025 if dim == 2 else 0.05
    x, kind, p, lo, hi = (tank_2d if dim == 2 else tank_3d)(l0=l0, shifting=False)
    V = np.array([0.4, 0.0] if dim == 2 else [0.3, -0.2, 0.0])
    steps, dt = 25, 1e-3
    t_end = steps * dt
    lo_m = [c - 0.05 for c in lo]
    hi_m = [c + 0.05 for c in hi]
    fixed = Simulation(x, kind, p, lo_m, hi_m, loads=True)
    table = TableMotion(dim, [0.0, 1.0], np.array([np.zeros(dim), V]), [0.0, 0.0], np.zeros(dim), [0, 0, 1])
    v0 = np.where((kind == FLUID)[:, None], V, 0.0)
    moving = Simulation(x, kind, p, lo_m, hi_m, v=v0, loads=True, moving=[(_solid_ids(kind), table)])
    for _ in range(steps):
        fixed.step(dt=dt)
        moving.step(dt=dt)
    a, b = fixed.to_numpy(), moving.to_numpy()
    fl = kind == FLUID
    assert np.abs(b["x"][fl] - V * t_end - a["x"][fl]).max() <= 1e-9 * l0
    assert np.abs(b["v"][fl] - V - a["v"][fl]).max() <= 1e-9
    assert np.abs(b["p"] - a["p"]).max() <= 1e-6 * np.abs(a["p"]).max()
    assert np.abs(a["v"][fl]).max() > 1e-4   # the still water does move a little (it settles)


def test_work_is_the_load_times_the_displacement(f64):
    """W booked on the device = -sum over steps of the solid's impulse . its displacement
    (d(t + dt) - d(t) of the pure translation), from the loads taken each step."""
    x, kind, p, lo, hi = tank_2d(l0=0.025)
    ids = _solid_ids(kind)
    m = SineMotion(2, [0.01, 0.0], 0.0, [0.15, 0.1], None, 0.5, 0.0, 0.0)
    sim = Simulation(x, kind, p, [c - 0.1 for c in lo], [c + 0.1 for c in hi], loads=True, moving=[(ids, m)])
    w = 0.0
    for _ in range(60):
        t0 = sim.time
        sim.step(dt=1e-3)
        imp, _ = sim.take_impulse()
        w -= imp[ids].sum(0) @ (m.pose(sim.time).d - m.pose(t0).d) / 1e-3
    assert abs(w) > 1e-4
    assert sim.work_done() == pytest.approx(w, rel=1e-9)


def test_leak_region_moves_with_its_solid(f64):
    """A fluid particle inside the moved tank's floor is a leak; one where the floor was is not."""
    l0 = 0.025
    x, kind, p, lo, hi = tank_2d(l0=l0)
    n = len(x)
    shift = -4 * l0   # the tank placed 4 l0 lower from the start (a constant table)
    x = np.concatenate([x, [[0.15, -1.5 * l0 + shift], [0.15, -1.5 * l0]]])
    kind = np.concatenate([kind, [FLUID, FLUID]])
    still = TableMotion(2, [0.0, 1.0], np.array([[0.0, shift], [0.0, shift]]), [0.0, 0.0], np.zeros(2), None)
    region = (np.array([-3 * l0, -3 * l0]), np.array([0.3 + 3 * l0, 1.0]),
              np.array([-l0, -l0]), np.array([0.3 + l0, 2.0]), 0)
    sim = Simulation(x, kind, p, [-0.4, -0.4], [0.7, 1.0], loads=True, moving=[(_solid_ids(kind), still)],
                     solids=[region])
    sim.step(dt=1e-3)
    k = sim.to_numpy()["kind"]
    assert k[n] == REMOVED and k[n + 1] == FLUID
    assert (k[:n] != REMOVED).all()


SLOSH = """
name = "slosh_test"
[particles]
dim = 2
l0 = 0.02
[[fluid]]
lo = [0.0, 0.0]
hi = [0.4, 0.12]
[[wall]]
type = "tank"
name = "tank"
lo = [0.0, 0.0]
hi = [0.4, 0.24]
[[motion]]
solid = "tank"
type = "sine"
amplitude = [0.01, 0.0]
rotation_amplitude = 2.0
period = 0.6
[domain]
lo = [-0.2, -0.2]
hi = [0.6, 0.5]
[numerics]
dt = 1.0e-3
[run]
end_time = 0.12
output_interval = 0.01
"""


def _slosh(tmp_path, extra=""):
    path = tmp_path / "slosh.toml"
    path.write_text(SLOSH + extra)
    return load_scene(str(path))


def test_resume_of_a_moving_tank_continues_the_same_trajectory(tmp_path, f64):
    from taichi_mps.app.runner import Runner

    a = Runner(_slosh(tmp_path), str(tmp_path / "a"), quiet=True, checkpoint_every=0.06)
    a.execute()
    ref = a.sim.to_numpy()
    first = tmp_path / "a" / "checkpoints" / sorted(os.listdir(tmp_path / "a" / "checkpoints"))[0]
    b = Runner(_slosh(tmp_path), str(tmp_path / "b"), quiet=True, resume=str(first))
    assert a.sim.steps - b.sim.steps >= 50
    b.execute()
    got = b.sim.to_numpy()
    assert b.sim.steps == a.sim.steps
    assert np.abs(got["x"] - ref["x"]).max() <= 1e-10
    assert b.sim.work_done() == pytest.approx(a.sim.work_done(), rel=1e-9, abs=1e-15)
    assert abs(a.sim.work_done()) > 0.0
    from taichi_mps.io import probes_csv

    rows = probes_csv.read(str(tmp_path / "a" / "probes.csv"))
    assert rows["W_solids"][-1] == pytest.approx(a.sim.work_done(), rel=1e-9)


@pytest.mark.parametrize("change, message", [
    ('solid = "tank"', None),
    ('solid = "tnak"', r"motion\[0\]\.solid.*tnak.*the name of a \[\[wall\]\] \(tank\)"),
    ("period = 0.6", None),
    ("period = -1.0", "period"),
    ("phase = 10.0", None),
    ("phase = 10.0\nfile = \"x.csv\"", 'file: not used by type = "sine"'),
])
def test_motion_keys_are_checked(tmp_path, change, message):
    text = SLOSH
    key = change.split(" = ")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(key + " =")]
    at = lines.index("[[motion]]") + 1
    lines.insert(at, change)
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines))
    if message is None:
        load_scene(str(path))
    else:
        with pytest.raises(SceneError, match=message):
            load_scene(str(path))


@pytest.mark.parametrize("extra, message", [
    ({"motion.0.amplitude": [0.5, 0.0]}, "leaves the domain"),
    ({"motion.0.file": "t.csv"}, "not used by type"),
    ({"motion.0.axis": [0.0, 0.0, 1.0]}, "only in 3D"),
])
def test_bad_motions_are_refused_with_the_key(tmp_path, extra, message):
    path = tmp_path / "m.toml"
    path.write_text(SLOSH)
    sets = [f"{k}={v}" for k, v in extra.items()]
    with pytest.raises(SceneError, match=message):
        build(load_scene(str(path), sets))


def test_a_table_must_cover_the_run(tmp_path):
    (tmp_path / "short.csv").write_text("t, dx, dy\n0.0, 0.0, 0.0\n0.1, 0.001, 0.0\n")
    path = tmp_path / "m.toml"
    path.write_text(SLOSH.replace('type = "sine"\namplitude = [0.01, 0.0]\nrotation_amplitude = 2.0\nperiod = 0.6',
                                  'type = "table"\nfile = "short.csv"'))
    with pytest.raises(SceneError, match="covers t = 0 .. 0.1 s, not run.end_time"):
        build(load_scene(str(path)))
    (tmp_path / "short.csv").write_text("t, dx, dy\n0.0, 0.0, 0.0\n1.0, 0.01, 0.0\n")
    built = build(load_scene(str(path)))
    assert len(built.motions) == 1 and built.motions[0][0] == 0


# ---- wave makers, sponge, the sway theory ---------------------------------------------------
def test_wavenumber_solves_the_dispersion_relation():
    from taichi_mps.solver.motion import wavenumber

    for T, h in ((0.5, 1.0), (1.0, 0.2), (3.0, 0.1), (10.0, 5.0)):
        k = wavenumber(T, h, 9.81)
        assert (2 * np.pi / T) ** 2 == pytest.approx(9.81 * k * np.tanh(k * h), rel=1e-12)


@pytest.mark.parametrize("kind", ["piston", "flap"])
def test_wave_maker_stroke_follows_biesel(kind):
    from taichi_mps.solver.motion import biesel_ratio, wave_maker, wavenumber

    # the shallow-water limits kh (piston) and kh / 2 (flap), the deep-water limit 2
    assert biesel_ratio(kind, 1e-3) == pytest.approx(1e-3 if kind == "piston" else 5e-4, rel=1e-3)
    assert biesel_ratio(kind, 40.0) == pytest.approx(2.0, rel=0.06)
    H, T, h = 0.02, 1.0, 0.2
    m = wave_maker(kind, 2, H, T, h, 2.0, [0.0, 0.0], None)
    kh = wavenumber(T, h) * h
    if kind == "piston":
        stroke = 2 * m.a[0]
        assert m.theta_a == 0.0
    else:
        stroke = 2 * h * np.tan(abs(m.theta_a))
        # the paddle's top moves along +x while the sine is positive
        x, _ = m.place(np.array([[0.0, h]]), 2.0 + T / 4)
        assert x[0, 0] > 0
    assert stroke * biesel_ratio(kind, kh) == pytest.approx(H, rel=1e-12)


def test_sponge_damps_by_its_ramp_and_only_inside(precision):
    from taichi_mps.solver.sponge import Sponge
    from taichi_mps.state import ParticleState

    xs = np.array([[0.5, 0.1], [1.0, 0.1], [1.25, 0.1], [1.5, 0.1], [2.0, 0.1], [1.25, 0.9]])
    st = ParticleState(len(xs), 2)
    st.load(xs, np.full(len(xs), FLUID), v=np.tile([0.3, -0.2], (len(xs), 1)))
    sp = Sponge(st, [([1.0, 0.0], [2.0, 0.5], 0, 1.0, 2.0, 8.0)])
    sp.damp(0.01)
    v = st.v.to_numpy()
    s = np.clip((xs[:, 0] - 1.0) / 1.0, 0, 1)
    factor = np.exp(-8.0 * s ** 2 * 0.01)
    factor[0] = factor[-1] = 1.0   # outside the box
    assert np.allclose(v, np.array([0.3, -0.2]) * factor[:, None], rtol=1e-6 if precision == "f32" else 1e-14)


def test_sway_theory_is_quasi_static_for_slow_forcing():
    """Forced far below T1 the surface tilts with the acceleration: x_c - X - L/2 =
    -X'' L^2 / (12 g h), the centre of a plane tilted by -X''/g."""
    from taichi_mps.validate import sway

    L, h = sway.LENGTH, sway.DEPTH
    T1 = sway.linear_period(L, h)
    T = 40 * T1
    t = np.array([1.6 * T, 1.7 * T, 1.85 * T])
    got = sway.theory(T, t)
    w = 2 * np.pi / T
    acc = -sway.AMPLITUDE * w ** 2 * np.sin(w * t)   # past the ramp
    assert np.allclose(got, -acc * L ** 2 / (12 * 9.81 * h), rtol=2e-3, atol=1e-3 * np.abs(got).max())


def test_a_probe_fixed_to_a_moving_tank_reads_in_its_frame(tmp_path):
    """A water_level gauge and a kernel pressure probe with frame = "tank" read the same from
    the moved and rotated snapshot as fixed probes read from the tank where it was built."""
    from taichi_mps.scene.probes import make_probes

    probes = """
[[probe]]
name = "gauge"
kind = "water_level"
x = [0.05]
level = "depth"
frame = "tank"
[[probe]]
name = "p"
kind = "pressure"
method = "kernel"
position = [0.2, 0.05]
frame = "tank"
"""
    built = build(_slosh(tmp_path, probes))
    moving = make_probes(built.scene, built.x, built.kind, built.motions)
    fixed = make_probes(built.scene, built.x, built.kind)
    m = built.motions[0][2]
    rng = np.random.default_rng(3)
    snap = {"x": built.x, "kind": built.kind, "p": rng.uniform(0, 1000, len(built.x)),
            "v": np.zeros_like(built.x), "n": np.zeros(len(built.x))}
    t = 0.4   # the tank displaced and turned by about 2 degrees
    moved = dict(snap, x=m.place(built.x, t)[0])
    assert np.abs(m.place(built.x, t)[0] - built.x).max() > 0.005
    for a, b in zip(moving, fixed):
        assert a(moved, t) == pytest.approx(b(snap), rel=1e-9)
    with pytest.raises(SceneError, match=r"probe\[0\]\.frame"):
        _slosh(tmp_path, probes.replace('frame = "tank"', 'frame = "lid"', 1))


def _views(tmp_path, apply, extra=()):
    from taichi_mps.state import FLUID as _F

    sc = load_scene(str(_write(tmp_path)), [f"motion.0.apply={apply}", *extra])
    b = build(sc)
    sim = Simulation(b.x, b.kind, b.params, sc.domain.lo, sc.domain.hi, v=b.v, solids=b.regions, loads=True,
                     moving=b.moving(), frame_motion=b.frame_motion())
    m = b.motions[0][2]
    fl = b.kind == _F
    xc, check = [], []
    while sim.time < 0.45 - 1e-9:
        info = sim.step(dt=1e-3)
        x = sim.state.x.to_numpy()[fl]
        xc.append((m.to_built(x, sim.time) if apply == "walls" else x).mean(0))
        check.append(info.health.energy_change)
    out = np.array(xc), np.array(check), sim.work_done()
    sim.release()
    return out


def _write(tmp_path):
    path = tmp_path / "views.toml"
    path.write_text(SLOSH)
    return path


def test_the_tank_fixed_view_agrees_with_moving_walls(tmp_path, f64):
    """The same sway and roll, started from rest (a ramp), as moving walls and as the frame's
    inertial forces on a fixed tank: the water's centre of mass in the tank's frame agrees
    (measured: 1.5% of its swing).  (Without a ramp the two start differently: water at rest
    in the world against water at rest in the tank.)"""
    a, ca, wa = _views(tmp_path, "walls", ["motion.0.ramp=0.3"])
    b, cb, wb = _views(tmp_path, "frame", ["motion.0.ramp=0.3"])
    swing = np.abs(a - a[0]).max(0)
    assert swing[0] > 5e-3   # the water does slosh
    assert np.abs(a - b).max(0)[0] <= 0.03 * swing[0]
    assert np.abs(a - b).max(0)[1] <= 0.03 * swing[0]
    assert wa > 0 and wb > 0   # both views put work in


def test_incident_and_reflected_waves_are_separated():
    """Mansard & Funke's three-gauge separation recovers a synthetic incident + reflected wave."""
    from taichi_mps.validate.wavemaker import fit, separate

    k, w = 5.0, 2 * np.pi
    xg = [0.6, 1.0, 1.4]
    t = np.linspace(0, 10, 2001)
    aI, aR, phI, phR = 0.01, 0.0012, 0.3, -1.1
    z = []
    for x in xg:
        eta = 0.2 + aI * np.cos(w * t - k * x + phI) + aR * np.cos(w * t + k * x + phR)
        A, B, C = fit(t, eta, w)
        assert C == pytest.approx(0.2, abs=1e-12)
        z.append(A - 1j * B)
    I, R = separate(z, xg, k)
    assert abs(I) == pytest.approx(aI, rel=1e-9) and abs(R) == pytest.approx(aR, rel=1e-9)
    assert -np.polyfit(xg, np.unwrap(np.angle(np.array(z) - R * np.exp(1j * k * np.array(xg)))), 1)[0] == \
        pytest.approx(k, rel=1e-9)


def test_response_peak_is_the_parabola_vertex():
    from taichi_mps.validate.sway import peak_period

    rs = [dict(ratio=r, response=1.0 - 4 * (r - 0.97) ** 2) for r in (0.8, 0.9, 0.95, 1.0, 1.05, 1.1)]
    assert peak_period(rs) == pytest.approx(0.97, abs=1e-12)


def test_a_moving_solid_has_its_load_in_its_own_frame_too(tmp_path):
    from taichi_mps.scene.loads import SolidLoads

    built = build(_slosh(tmp_path))
    sl = SolidLoads(built.scene, built.owner, built.motions)
    m = built.motions[0][2]
    t = 0.45
    x = m.place(built.x, t)[0]
    f = np.random.default_rng(5).normal(size=built.x.shape)
    loads = {ld.name: ld for ld in sl.measure(x, f, t)}
    ids = built.motions[0][1]
    R = m.pose(t).R
    c = m.place(np.zeros((1, 2)), t)[0][0]   # moment_about defaults to the origin, carried along
    F = f[ids].sum(0)
    arm = x[ids] - c
    assert np.allclose(loads["tank"].force, F)
    assert np.allclose(loads["tank"].moment, [(arm[:, 0] * f[ids, 1] - arm[:, 1] * f[ids, 0]).sum()])
    assert np.allclose(loads["tank@body"].force, R.T @ F)
    assert abs(np.arctan2(R[1, 0], R[0, 0])) > 0.01   # the tank is turned


def test_adaptive_dt_sees_the_moving_walls_speed(f64):
    """A tank started impulsively at 1 m/s: the first dt keeps the walls within C l0 a step."""
    x, kind, p, lo, hi = tank_2d(l0=0.025, courant=0.2, dt=0.01)
    m = SineMotion(2, [0.05, 0.0], 0.0, [0.15, 0.1], None, 2 * np.pi * 0.05, 0.0, 0.0)   # a w = 1 m/s
    sim = Simulation(x, kind, p, [c - 0.1 for c in lo], [c + 0.1 for c in hi], loads=True,
                     moving=[(_solid_ids(kind), m)])
    assert sim.choose_dt() == pytest.approx(0.2 * 0.025 / 1.0, rel=1e-6)
