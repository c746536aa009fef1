"""The simulation's observer hook: called at the end of every phase and term, in order, without
changing the trajectory; a trace reads the state there (the pressure before the clamp)."""
import numpy as np

from taichi_mps.solver.simulation import PHASES, TERMS

from helpers import make_sim, tank_2d


def test_observers_see_every_phase_in_order_and_change_nothing(f64):
    case = tank_2d(l0=0.05, width=0.3, depth=0.2, dt=2e-3)
    a, b = make_sim(case), make_sim(case)
    seen, p_min = [], []

    def trace(sim, phase):
        seen.append((sim.steps, phase))
        if phase == "cg":   # after the solve, before negative pressures are clamped
            p_min.append(float(sim.state.p.to_numpy().min()))

    b.add_observer(trace)
    for _ in range(3):
        a.step()
        b.step()
    # a step's phases, each once and in order, the terms after their kernels (the default
    # runs all but the sponge, which a scene's zones add); "step" after the counters advanced
    run = tuple(t for t in TERMS if t != "sponge")
    order = (run[:2] + ("explicit",) + PHASES[2:5] + run[2:] + ("pressure_gradient",))
    assert set(order) == set(PHASES[1:-1]) | set(run)
    expect = []
    for k in range(3):
        expect += [(k, ph) for ph in order]
        expect.append((k + 1, "step"))
    assert [s for s in seen if s[1] != "grid"] == expect
    assert sum(1 for s in seen if s[1] == "grid") == 2 * 3   # the list is checked before and after the move
    assert len(p_min) == 3
    for name in ("x", "v", "p"):
        assert np.array_equal(a.to_numpy()[name], b.to_numpy()[name]), name
    b.remove_observer(trace)
    b.step()
    assert seen[-1] == (3, "step")
    a.release()
    b.release()
