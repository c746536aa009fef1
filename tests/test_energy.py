"""The energy budget and particle-quality figures (scene/energy.py), the health checks that
use them, and the momentum-conserving pressure force."""
import numpy as np
import pytest

from taichi_mps.scene.energy import EnergyBudget, close_fraction
from taichi_mps.scene.schema import scene_from_dict
from taichi_mps.state import FLUID

from helpers import lattice

DAM = {
    "particles": {"dim": 2, "l0": 0.01},
    "domain": {"lo": [-0.1, -0.1], "hi": [1.1, 1.0]},
    "fluid": [{"lo": [0.0, 0.0], "hi": [0.2, 0.4]}],
    "wall": [{"type": "tank", "lo": [0.0, 0.0], "hi": [0.8, 0.6]}],
}


def column():
    scene = scene_from_dict(DAM)
    from taichi_mps.scene.build import build_particles

    x, kind, v = build_particles(scene)
    return scene, x, kind, v


def snap_of(x, kind, v=None, n=None):
    return {"x": x, "kind": kind, "v": np.zeros_like(x) if v is None else v, "p": np.zeros(len(x)),
            "n": np.zeros(len(x)) if n is None else n}


def test_released_energy_is_the_analytic_one():
    scene, x, kind, v = column()
    b = EnergyBudget(scene, x, kind, v)
    m = 1000.0 * 0.2 * 0.4  # kg per metre
    h = 0.2 * 0.4 / 0.8     # flat depth in the 0.8 m tank
    assert b.released == pytest.approx(m * 9.81 * (0.2 - h / 2), rel=1e-12)
    assert b.speed_scale == pytest.approx(np.sqrt(2 * 9.81 * 0.4), rel=1e-12)


def test_energy_change_of_a_known_motion():
    scene, x, kind, v = column()
    b = EnergyBudget(scene, x, kind, v)
    fluid = kind == FLUID
    moved = x.copy()
    moved[fluid, 1] -= 0.05                  # the whole column 5 cm down: -M g 0.05
    vel = np.zeros_like(x)
    vel[fluid] = [1.0, 0.0]                  # and moving at 1 m/s: + M/2
    d = b.measure(snap_of(moved, kind, vel))
    M = 1000.0 * 0.2 * 0.4
    assert d["change"] == pytest.approx(-M * 9.81 * 0.05 + 0.5 * M, rel=1e-10)
    assert d["growth"] == pytest.approx(d["change"] / b.released, rel=1e-12)
    assert d["speed_ratio"] == pytest.approx(1.0 / b.speed_scale, rel=1e-12)
    assert b.measure(snap_of(x, kind))["change"] == pytest.approx(0.0, abs=1e-9)


def test_nothing_to_release_the_scale_is_M_g_l0():
    """No tank (or a still one): nothing can be released, and the growth is measured against
    M g l0, the energy of the fluid settling by one spacing; no gravity, no scale."""
    from taichi_mps.scene.build import build_particles

    for raw in (dict(DAM, wall=[]), dict(DAM, fluid=[{"lo": [0.0, 0.0], "hi": [0.8, 0.4]}])):
        scene = scene_from_dict(raw)
        x, kind, v = build_particles(scene)
        b = EnergyBudget(scene, x, kind, v)
        M = 1000.0 * 0.01 ** 2 * int((kind == FLUID).sum())
        assert np.isnan(b.released) and b.scale == pytest.approx(M * 9.81 * 0.01, rel=1e-12)
        moved = x.copy()
        moved[kind == FLUID, 1] += 0.001
        assert b.measure(snap_of(moved, kind))["growth"] == pytest.approx(0.1, rel=1e-9)
    scene = scene_from_dict(dict(DAM, physics={"gravity": [0.0, 0.0]}))
    x, kind, v = build_particles(scene)
    assert np.isnan(EnergyBudget(scene, x, kind, v).scale)


def test_the_step_energy_check_sums_what_the_budget_does(precision):
    """The energy change the health check sums on the device every step equals the budget's
    (numpy, float64) from the same state, to 1e-9 (f64) / 1e-4 (f32) of M g l0, over a dam
    break's first steps."""
    from taichi_mps.scene.build import build
    from taichi_mps.solver.simulation import Simulation

    scene = scene_from_dict(DAM)
    b = build(scene)
    budget = EnergyBudget(scene, b.x, b.kind, b.v)
    sim = Simulation(b.x, b.kind, b.params, scene.domain.lo, scene.domain.hi, v=b.v, solids=b.regions)
    try:
        scale = int((b.kind == FLUID).sum()) * 1000.0 * 0.01 ** 2 * 9.81 * 0.01
        for _ in range(3):
            for _ in range(10):
                info = sim.step(1e-3)
            ref = budget.measure(sim.to_numpy())["change"]
            assert abs(ref) > 1e-3 * scale
            assert info.health.energy_change == pytest.approx(ref, abs=(1e-9 if precision == "f64" else 1e-4) * scale)
    finally:
        sim.release()


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3D: suite time (one code path)
def test_energy_terms_sum_to_the_step_and_free_fall_loses_half_g2dt2(dim, precision):
    """The per-term budget (solver/energy_terms.py) sums to E(end) - E(start) of every step
    (the health check's own sum) over a still tank's first steps; and particles
    too far apart to interact (no pressure, collision or shift) lose exactly the symplectic
    Euler step's -1/2 m |g|^2 dt^2 each per step, all of it in the explicit term."""
    from taichi_mps.solver.energy_terms import EnergyTerms
    from taichi_mps.solver.params import SolverParams
    from taichi_mps.solver.simulation import TERMS, Simulation
    from helpers import make_sim, tank_2d, tank_3d

    tol = 1e-9 if precision == "f64" else 2e-4
    case = (tank_2d if dim == 2 else tank_3d)(l0=0.05, width=0.3, depth=0.2, dt=2e-3)
    sim = make_sim(case)
    budget = EnergyTerms(sim)
    try:
        scale = float((np.asarray(case[1]) == FLUID).sum()) * 1000.0 * 0.05 ** dim * 9.81 * 0.05
        e0 = 0.0
        for _ in range(5):
            info = sim.step()
            terms = budget.steps[sim.steps][2]
            assert set(terms) == set(TERMS) - {"sponge"}   # the sponge only with zones
            assert sum(terms.values()) == pytest.approx(info.health.energy_change - e0, abs=tol * scale)
            e0 = info.health.energy_change
        assert sum(budget.totals().values()) == pytest.approx(e0, abs=tol * scale)
    finally:
        budget.detach()
        sim.release()
    # a sparse cloud: 4 l0 apart, beyond every radius
    l0, dt, n = 0.01, 1e-3, 9
    x = np.stack(np.meshgrid(*[np.arange(3) * 4 * l0] * (dim - 1), np.arange(3) * 4 * l0 + 0.5,
                             indexing="ij"), -1).reshape(-1, dim)[:n]
    sim = Simulation(x, np.full(len(x), FLUID), SolverParams(dim=dim, l0=l0, dt=dt, courant=0.0),
                     [-1.0] * dim, [1.0] * dim)
    budget = EnergyTerms(sim)
    try:
        for _ in range(4):
            sim.step()
        m = 1000.0 * l0 ** dim
        t = budget.totals()
        assert t["gravity_viscosity"] == pytest.approx(-0.5 * len(x) * m * 9.81 ** 2 * dt ** 2 * 4,
                                                       rel=1e-9 if precision == "f64" else 1e-3)
        for k in ("pressure", "fluid_collision", "shifting"):
            assert abs(t[k]) <= 1e-12 * abs(t["gravity_viscosity"]) + (0 if precision == "f64" else 1e-9), k
    finally:
        sim.release()


def test_close_fraction_against_brute_force():
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        x = rng.uniform(0, 1, (300, dim))
        fluid = rng.uniform(size=300) < 0.7
        d = 0.06 if dim == 2 else 0.12
        D = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))
        np.fill_diagonal(D, np.inf)
        want = (D.min(1) < d)[fluid].mean()
        assert close_fraction(x, fluid, d) == pytest.approx(want, abs=0)


def test_surface_and_spray_fractions():
    scene, x, kind, v = column()
    b = EnergyBudget(scene, x, kind, v)
    assert np.isnan(b.measure(snap_of(x, kind))["surface_fraction"])  # n not computed yet
    n = np.full(len(x), b.n0)
    fluid = np.flatnonzero(kind == FLUID)
    n[fluid[:10]] = 0.9 * b.n0   # surface
    n[fluid[10:15]] = 0.1 * b.n0  # spray (and surface)
    d = b.measure(snap_of(x, kind, n=n))
    assert d["surface_fraction"] == pytest.approx(15 / len(fluid))
    assert d["spray_fraction"] == pytest.approx(5 / len(fluid))


def test_energy_policy_warns_once_or_stops():
    from taichi_mps.solver.health import HealthPolicy
    from taichi_mps.solver.settings import Health

    warn = HealthPolicy(Health(), adaptive=False, n_fluid0=10, energy_scale=100.0, energy_scale_name="M g l0")
    assert warn.judge_energy(0.5, 0.1).warnings == ()
    first = warn.judge_energy(2.0, 0.2)
    assert first.action == "ok" and "energy growth" in first.warnings[0] and "2% of M g l0" in first.warnings[0]
    assert warn.judge_energy(3.0, 0.3).warnings == ()
    stop = HealthPolicy(Health(energy="stop"), adaptive=False, n_fluid0=10, energy_scale=100.0)
    v = stop.judge_energy(2.0, 0.2)
    assert v.action == "stop" and not v.undo
    # no scale (no gravity): no check
    assert HealthPolicy(Health(energy="stop"), adaptive=False, n_fluid0=10).judge_energy(1e9, 0.2).action == "ok"


def _random_cloud(dim, seed=11, l0=0.1):
    rng = np.random.default_rng(seed)
    side = 8 if dim == 2 else 5
    g = lattice(dim, side) * l0
    return g + rng.uniform(-0.2, 0.2, g.shape) * l0, rng


def _pressure_velocity_change(x, p_values, dim, l0, dt, **params):
    """The velocity change of the correction step (u' = -dt/rho grad p) on an all-fluid cloud."""
    from taichi_mps.solver.params import SolverParams
    from taichi_mps.solver.simulation import Simulation

    p = SolverParams(dim=dim, l0=l0, nu=0.0, **params)
    sim = Simulation(x, np.full(len(x), FLUID), p, [-1.0] * dim, [2.0] * dim)
    sim.rebuild_neighbours()
    sim.state.p.from_numpy(p_values)
    sim.state.v.fill(0)
    sim.kernels.correct(dt)
    dv = sim.state.v.to_numpy()
    sim.release()
    return dv


@pytest.mark.parametrize("dim", [2, 3])
def test_symmetric_and_adjoint_pressure_forces_conserve_momentum(dim, f64):
    """Khayyer & Gotoh's antisymmetric form and the adjoint of the corrected divergence:
    on a random cloud with random pressures the pressure forces sum to zero (round-off);
    the standard form's do not."""
    x, rng = _random_cloud(dim)
    pv = rng.uniform(0, 1000, len(x))
    out = {}
    for force in ("symmetric", "adjoint", "standard"):
        dv = _pressure_velocity_change(x, pv, dim, 0.1, 1e-3, pressure_gradient=force)
        out[force] = np.abs(dv.sum(0)).max() / np.abs(dv).sum()
    assert out["symmetric"] < 1e-13 and out["adjoint"] < 1e-13, out
    assert out["standard"] > 1e-4, out


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("source_gradient", ["standard", "corrected"])
def test_adjoint_pressure_force_is_minus_the_adjoint_of_the_divergence(dim, source_gradient, f64):
    """sum_i u_i . <grad p>_i = -sum_j p_j <div u>_j for random u and p on a random cloud,
    with the divergence of the PPE source (computed independently by ops.divergence)."""
    from taichi_mps.solver import ops

    x, rng = _random_cloud(dim, seed=5)
    pv = rng.uniform(0, 1000, len(x))
    u = rng.normal(size=x.shape)
    dt, rho = 1e-3, 1000.0
    # guard 0.9: on this cloud some neighbourhoods take the correction, some fall back
    dv = _pressure_velocity_change(x, pv, dim, 0.1, dt, pressure_gradient="adjoint", source_gradient=source_gradient,
                                   guard=0.9)
    grad_p = -rho * dv / dt
    div = ops.divergence(x, u, 0.1, re_ratio=2.1, method=source_gradient, guard=0.9)
    lhs, rhs = (u * grad_p).sum(), -(pv * div).sum()
    assert lhs == pytest.approx(rhs, rel=1e-10)
    assert abs(lhs) > 1e-3 * np.abs(u * grad_p).sum()     # not a trivial 0 = 0


def test_default_method_keeps_the_energy_budget_in_a_coarse_dam_break(tmp_path, f64):
    """The package default on the Koshizuka-Oka dam break at L/10 to t = 1.5 s (the front
    hits the wall at ~0.4 s, the reflected wave plunges at ~0.8-1.1 s, where the old default
    blew up): completed without warnings, E - E0 never above +1% of the releasable energy,
    no particle faster than 2.5 sqrt(2 g H), at most 0.5% of the fluid lost."""
    from taichi_mps.app.runner import Runner
    from taichi_mps.io import probes_csv
    from taichi_mps.scene.catalog import resolve_scene
    from taichi_mps.scene.schema import load_scene

    scene = load_scene(resolve_scene("dam_break_2d"), ["particles.l0=0.0146", "run.end_time=1.5",
                                                      "render.frame_interval=0.0", "run.snapshot_interval=0.0"])
    s = Runner(scene, str(tmp_path / "o"), quiet=True).execute()
    assert s["status"] == "completed" and not s["warnings"], (s["status"], s["warnings"])
    cols = probes_csv.read(str(tmp_path / "o" / "probes.csv"))
    assert cols["t"][-1] == pytest.approx(1.5)
    assert max(cols["energy_growth"]) <= 0.01
    assert max(cols["speed_ratio"]) <= 2.5
    assert s["removed_particles"] <= 0.005 * s["particles"]["fluid"]


def test_removed_particles_keep_their_energy_in_the_budget(tmp_path):
    """A block falling out of a wall-less domain, every particle removed on its way out: the
    budget E + E_removed - E0 is the time integrator's own loss and nothing else.  In free fall
    the symplectic Euler step loses exactly 1/2 m g^2 dt per particle per step, so until the
    first removal E_change = -1/2 M g^2 dt t, afterwards between that and its value at the
    first removal (a removed particle keeps the energy it left with), never a jump of the
    removed particles' energy; the same to round-off with the origin 10 m lower."""
    from helpers import TINY, cli
    from taichi_mps.io.probes_csv import read

    text = TINY.replace('[[wall]]\ntype = "tank"\nlo = [0.0, 0.0]\nhi = [0.3, 0.4]\n', "")
    text = text.replace("end_time = 0.1", "end_time = 0.4").replace("lo = [-0.5, -0.5]", "lo = [-0.5, -0.2]")
    text += '\n[health]\nlost = "warn"\n'
    m, g, dt = 1000 * 0.05 ** 2, 9.81, 2e-3
    runs = []
    for shift in (0.0, 10.0):
        t = text if not shift else text.replace("lo = [0.0, 0.0]\nhi = [0.3, 0.3]", "lo = [0.0, 10.0]\nhi = [0.3, 10.3]") \
            .replace("lo = [-0.5, -0.2]", "lo = [-0.5, 9.8]").replace("hi = [0.8, 1.5]", "hi = [0.8, 11.5]")
        (tmp_path / f"f{shift:g}.toml").write_text(t)
        out = tmp_path / f"o{shift:g}"
        r = cli(str(tmp_path / f"f{shift:g}.toml"), "--out", str(out), "--no-render", "--quiet")
        rows = read(str(out / "probes.csv"))
        assert rows["n_fluid"][-1] == 0 and rows["n_removed"][-1] == 36, r.stderr
        runs.append(rows)
    rows = runs[0]
    scale = m * 36 * g * 0.15                        # the block's potential energy above its floor
    loss = [0.5 * m * n * g * g * dt * t for t, n in zip(rows["t"], [36] * len(rows["t"]))]
    first = next(k for k, n in enumerate(rows["n_removed"]) if n > 0)
    for k, ch in enumerate(rows["E_change"]):
        if k < first:
            assert ch == pytest.approx(-loss[k], abs=1e-4 * scale), (rows["t"][k], ch, -loss[k])
        else:
            assert -loss[k] - 1e-4 * scale <= ch <= -loss[first - 1] + 1e-4 * scale, (rows["t"][k], ch)
    assert rows["E_removed"][-1] != 0.0 and rows["E_removed"][first - 1] == 0.0
    assert runs[1]["E_change"] == pytest.approx(rows["E_change"], abs=1e-6 * scale)
