"""Whole-run average of the MPS-Basic dam break (t = 0 .. T): wall time, p-steps/s, builds."""
import sys, time
from taichi_mps import backend
backend.init(arch="cpu", precision="f64")
from taichi_mps.app.bench import select
from taichi_mps.solver.simulation import Simulation
l0 = float(sys.argv[1]); T = float(sys.argv[2])
(case,) = select([f"mpsbasic_2d:{l0}"])
x, kind, p, lo, hi = case.make()
sim = Simulation(x, kind, p, lo, hi)
sim.step()  # JIT
b0, s0, it0 = sim.list_builds, sim.steps, sim.cg_iterations_total
t = time.perf_counter()
while sim.time < T:
    sim.step()
w = time.perf_counter() - t
n = sim.steps - s0
print(f"l0 {l0}: {n} steps to t = {sim.time:.3f} s in {w:.1f} s: {w / n * 1e3:.2f} ms/step, "
      f"{len(x) * n / w:.0f} particle-steps/s, CG {(sim.cg_iterations_total - it0) / n:.1f} it/step, "
      f"list builds {(sim.list_builds - b0) / n:.2f}/step, removed {sim.removed}")
