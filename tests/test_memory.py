"""The memory guard's model (taichi_mps.solver.memory) against what a simulation allocates:
its Taichi fields counted one by one, and the growth of the process's resident memory over
a run; a list or band that must grow past the memory left stops the run cleanly."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import taichi as ti

from helpers import ROOT, make_sim, tank_2d, tank_3d
from taichi_mps.solver import memory
from taichi_mps.state import FLUID, WALL


def _allocated(sim):
    """Bytes of every Taichi field the simulation's parts own."""
    w = sim.workers
    owners = (sim.state, sim.grid, w.nlist, w.ppe, w.kernels, sim.pcg, sim.coarse, sim.undo_buffer, sim.health,
              w.shifting, w.collision)
    total = 0
    for owner in [o for o in owners if o is not None]:
        for f in vars(owner).values():
            if isinstance(f, (ti.ScalarField, ti.MatrixField)):
                comps = f.n * f.m if isinstance(f, ti.MatrixField) else 1
                total += int(np.prod(f.shape or (1,))) * comps * np.dtype(ti.lang.util.to_numpy_type(f.dtype)).itemsize
    return total


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("pre", ["twolevel", "jacobi"])
def test_the_model_counts_the_fields_a_simulation_allocates(dim, pre, precision):
    """field_bytes(n, ...) is the sum of the simulation's field sizes to 3%, for 2D and 3D,
    f64 and f32, with stored pair weights and the two-level band or without either."""
    pw = pre == "twolevel"
    make = tank_2d if dim == 2 else tank_3d
    case = make(l0=0.01 if dim == 2 else 0.05, pair_weights=pw, preconditioner=pre)
    sim = make_sim(case)
    try:
        got = _allocated(sim)
        n = sim.state.capacity
        unknowns = int(np.isin(case[1], (FLUID, WALL)).sum())
        est = memory.field_bytes(n, dim, case[2], precision, int(sim.grid.ncell_total[None]),
                                 sim.pcg.preconditioner, unknowns=unknowns)
        assert sim.pcg.preconditioner == pre
        assert est == pytest.approx(got, rel=0.03), (est, got)
    finally:
        sim.release()


_MEASURE = """
import json, sys
def vm(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
from taichi_mps import backend
backend.init(arch="cpu", precision="f64", quiet=True)
base = vm("VmRSS")
from taichi_mps.scene.schema import load_scene
from taichi_mps.scene.build import build, grid_shape
from taichi_mps.solver.memory import estimate_bytes
from taichi_mps.solver.simulation import Simulation
s = load_scene(sys.argv[1], ["particles.l0=" + sys.argv[2]])
b = build(s)
sim = Simulation(b.x, b.kind, b.params, s.domain.lo, s.domain.hi, v=b.v, solids=b.regions)
for _ in range(3):
    sim.step()
snap = sim.to_numpy()
est = estimate_bytes(len(b.x), s.particles.dim, b.params, "f64", grid_shape(s, b.params), sim.pcg.preconditioner)
print(json.dumps({"n": len(b.x), "grew": vm("VmHWM") - base, "est": est, "pre": sim.pcg.preconditioner}))
"""


@pytest.mark.parametrize("scene, l0", [("dam_break_2d", 0.001),
                                       pytest.param("dam_break_3d", 0.05, marks=pytest.mark.slow)])
def test_the_guard_covers_the_memory_a_run_uses(scene, l0):
    """A run's resident memory grows, from the runtime's start to its third step, by no more
    than the guard's estimate and by more than 40% of it (the estimate is not a blanket
    over-count): 50k particles in 2D, 28k in 3D, both with the two-level preconditioner."""
    r = subprocess.run([sys.executable, "-c", _MEASURE, str(ROOT / "scenes" / f"{scene}.toml"), str(l0)],
                       capture_output=True, text=True, timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout.strip().splitlines()[-1])
    assert m["pre"] == "twolevel"
    assert 0.4 * m["est"] < m["grew"] <= m["est"], m


def test_a_list_that_cannot_grow_stops_the_run_as_failed(tmp_path, f64, monkeypatch):
    """check_growth refuses an allocation over 90% of the memory left, naming it; in a run,
    the refusal is a failed run (exit 3) whose last checkpoint is from before it."""
    from helpers import TINY
    from taichi_mps import backend
    from taichi_mps.app import cli
    from taichi_mps.solver import simulation

    monkeypatch.setattr(backend, "available_memory", lambda: 2**30)
    memory.check_growth("neighbour list", 2**29)
    with pytest.raises(memory.MemoryShort, match=r"the neighbour list must grow by 1\.00 GiB and 1\.00 GiB"):
        memory.check_growth("neighbour list", 2**30)

    real = simulation.Simulation.step
    calls = []

    def step(self, *a, **k):
        calls.append(1)
        if len(calls) == 30:
            memory.check_growth("neighbour list", 2**31)
        return real(self, *a, **k)

    monkeypatch.setattr(simulation.Simulation, "step", step)
    (tmp_path / "s.toml").write_text(TINY.replace("output_interval = 0.01",
                                                  "output_interval = 0.01\ncheckpoint_interval = 0.02"))
    rc = cli.main([str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-render", "--quiet"])
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert rc == 3 and s["status"] == "failed" and "out of memory: the neighbour list" in s["reason"]
    assert s["last_checkpoint"].endswith("checkpoint_000000020.npz") and s["steps"] == 29
    assert math.isclose(s["simulated_time"], 29 * 2e-3)
