"""Loads as the step's own reaction (solver/reaction.py): what the solids receive balances what
the fluid received from them, checked against the fluid's momentum, which the loads never see."""
import numpy as np
import pytest

from taichi_mps.scene import geometry as builder
from taichi_mps.solver.params import SolverParams
from taichi_mps.solver.simulation import Simulation
from taichi_mps.state import FLUID, REMOVED


def _dam_break(dim, **numerics):
    """A column 4 x 8 l0 (x 4 l0 in 3D) at the left of a tank 12 l0 wide: it hits the far wall
    within 60 steps of 2 ms."""
    l0 = 0.025 if dim == 2 else 0.05
    side = [0.1] * (dim - 1)
    fluid = builder.fluid_box([0.0] * dim, side + [0.2] if dim == 2 else [0.2, 0.2, 0.4], l0)
    inner = [0.3] * (dim - 1) + [0.3] if dim == 2 else [0.6, 0.2, 0.5]
    walls = builder.tank([0.0] * dim, inner, l0)
    x, kind = builder.combine(fluid, walls)
    p = SolverParams.for_method("default", dim, l0, **numerics)
    return x, kind, p, [-5 * l0] * dim, [c + 0.5 for c in inner]


def _momentum(sim, n):
    snap = sim.to_numpy()
    moving = np.isin(snap["kind"][:n], [FLUID, REMOVED])
    return sim.params.rho * sim.params.l0 ** sim.dim * snap["v"][:n][moving].astype(np.float64).sum(0)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_solids_impulse_is_what_the_fluid_lost_with_a_conserving_force(dim, precision):
    """With a pressure force whose fluid pairs cancel (the adjoint form), no shifting, the
    dynamic collision between fluid pairs and Koshizuka's against walls: over a dam break's
    first impact (60 steps, read in three intervals), P(T) - P(0) = M g T - J to round-off,
    J the impulse booked on every wall and dummy particle -- viscosity, the wall collision and
    the pressure force all included.  The default's corrected force leaves a residual."""
    x, kind, p, lo, hi = _dam_break(dim, pressure_gradient="adjoint", shifting=False)
    n = len(x)
    mass = p.rho * p.l0 ** dim * int((kind == FLUID).sum())
    sim = Simulation(x, kind, p, lo, hi, loads=True)
    try:
        total, collided = np.zeros(dim), False
        for _ in range(3):
            for _ in range(20):
                sim.step(2e-3)
            imp, span = sim.take_impulse()
            assert span == pytest.approx(0.04)
            total += imp.astype(np.float64).sum(0)
            # every booked impulse sits on a wall or dummy particle
            assert not np.abs(imp[:n][kind == FLUID]).any()
        vmax = np.abs(sim.to_numpy()["v"][:n][kind == FLUID]).max()
        collided = vmax > 0.1
        assert sim.removed == 0 and collided
        g = np.array(p.gravity)
        residual = _momentum(sim, n) - mass * g * sim.time + total
        scale = mass * 9.81 * sim.time
        assert np.allclose(total, sim.impulse_total)
        assert np.abs(residual).max() < (1e-9 if precision == "f64" else 2e-4) * scale, residual / scale
        # the floor carries most of the weight: the loads are not zero by accident
        assert -total[-1] > 0.3 * scale
    finally:
        sim.release()


@pytest.mark.parametrize("dim", [2, 3])
def test_a_still_tank_balances_to_round_off_with_a_conserving_force(dim, precision):
    """A tank filled at rest (the adjoint force, no shifting), 60 steps from p = 0 while the
    pressure builds: P(T) - P(0) = M g T - J to round-off, and the walls then carry the weight
    (the last interval's mean within 2% of M g: the water has settled to rest)."""
    l0 = 0.025 if dim == 2 else 0.05
    inner = [0.2] * (dim - 1) + [0.2]
    fluid = builder.fluid_box([0.0] * dim, inner, l0)
    walls = builder.tank([0.0] * dim, [0.2] * (dim - 1) + [0.3], l0)
    x, kind = builder.combine(fluid, walls)
    p = SolverParams.for_method("default", dim, l0, pressure_gradient="adjoint", shifting=False)
    n = len(x)
    mass = p.rho * l0 ** dim * int((kind == FLUID).sum())
    sim = Simulation(x, kind, p, [-5 * l0] * dim, [0.2 + 5 * l0] * (dim - 1) + [0.8], loads=True)
    try:
        for _ in range(40):
            sim.step(2e-3)
        imp, _ = sim.take_impulse()
        for _ in range(20):
            sim.step(2e-3)
        last, span = sim.take_impulse()
        total = (imp + last).astype(np.float64).sum(0)
        residual = _momentum(sim, n) - mass * np.array(p.gravity) * sim.time + total
        scale = mass * 9.81 * sim.time
        assert np.abs(residual).max() < (1e-9 if precision == "f64" else 2e-4) * scale, residual / scale
        assert last.astype(np.float64).sum(0)[-1] / span == pytest.approx(-mass * 9.81, rel=0.02)
    finally:
        sim.release()


def test_the_default_force_leaves_an_internal_residual(f64):
    """The same dam break with the default (corrected, minimum-pressure) force: its fluid pairs
    do not cancel, so the balance does not close -- the residual the run reports."""
    x, kind, p, lo, hi = _dam_break(2, shifting=False)
    n = len(x)
    mass = p.rho * p.l0 ** 2 * int((kind == FLUID).sum())
    sim = Simulation(x, kind, p, lo, hi, loads=True)
    try:
        for _ in range(60):
            sim.step(2e-3)
        imp, _ = sim.take_impulse()
        residual = _momentum(sim, n) - mass * np.array(p.gravity) * sim.time + imp.sum(0)
        assert np.abs(residual).max() > 1e-4 * mass * 9.81 * sim.time
    finally:
        sim.release()


def test_an_undone_step_books_nothing(f64):
    """A step undone (a health retry) leaves the interval's impulse as it was."""
    x, kind, p, lo, hi = _dam_break(2)
    sim = Simulation(x, kind, p, lo, hi, loads=True)
    try:
        for _ in range(5):
            sim.step(2e-3)
        state = sim.state_dict()
        sim.step(2e-3)
        sim.undo()
        again = sim.state_dict()
        np.testing.assert_array_equal(state["impulse"], again["impulse"])
        sim.step(2e-3)
        imp, span = sim.take_impulse()
        assert span == pytest.approx(6 * 2e-3)
        assert np.abs(imp).sum() > np.abs(state["impulse"]).sum() > 0
    finally:
        sim.release()
