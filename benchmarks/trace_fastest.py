"""Trace a speed warning step by step: resume a run from one of its checkpoints and print, after
every step from ``--from`` on, the fastest fluid particles (or the one given by ``--particle``)
with what the pressure solve made of them.

    python benchmarks/trace_fastest.py SCENE CHECKPOINT --until T [--from T0] [--set KEY=VALUE ...]
                                       [--particle I] [--top 2] [--removed]

SCENE and the ``--set`` values must be the run's own (the checkpoint's fingerprint is checked,
as ``--resume`` does); run with ``TI_NUM_THREADS=1`` when the run was made with one thread, so
that the steps are the same.  Per particle and step: position, speed over the scene's speed
scale sqrt(2 g H), n*/n0, its PPE row (``surf`` 1: Dirichlet free surface, p = 0; ``act`` 1: an
unknown), its pressure after the solve and before the clamp of negative pressures (``p_raw``),
after the clamp (``p``), the PPE source, its fluid and wall neighbours within re_nd, and its
fluid neighbours' mean raw pressure and free-surface count.  With ``--removed``, instead: every
fluid particle the step removes (leaked into a wall region, or out of the domain), with its position and
velocity at the start of that step and its distance to the nearest wall particle.  CHECKPOINT
``-`` starts the scene from t = 0 instead.  README: "Spray at a wall, and X" (the 5 mm trace;
the 3D removed particles).  Diagnostic, not physics: it reads the pressure system's fields after
each solve.
"""
import argparse

import numpy as np

from taichi_mps import backend


def main():
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("scene")
    a.add_argument("checkpoint", help="a checkpoint_*.npz of the run (its checkpoints/ folder)")
    a.add_argument("--until", type=float, required=True, help="simulated time to stop at [s]")
    a.add_argument("--from", dest="t_from", type=float, default=0.0, help="print from this time on [s]")
    a.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    a.add_argument("--particle", type=int, help="trace this particle index instead of the fastest")
    a.add_argument("--top", type=int, default=2, help="how many of the fastest fluid particles")
    a.add_argument("--removed", action="store_true", help="print the particles each step removes instead")
    a.add_argument("--out", default="renders/trace", help="the resumed run's folder (overwritten)")
    args = a.parse_args()

    from taichi_mps.scene.catalog import resolve_scene
    from taichi_mps.scene.schema import load_scene

    scene = load_scene(resolve_scene(args.scene), args.overrides)
    scene.run.end_time = args.until
    backend.init(arch="cpu", precision="f64", quiet=True)
    from taichi_mps.app.runner import Runner
    from taichi_mps.state import FLUID, REMOVED, WALL

    run = Runner(scene, args.out, resume=None if args.checkpoint == "-" else args.checkpoint, overwrite=True,
                 quiet=True)
    sim, p = run.sim, run.params
    scale = run.outputs.budget.speed_scale
    solved = {}
    solve, step = sim._solve, sim.step

    def traced_solve():
        info = solve()
        ppe = sim.workers.ppe
        # read before the step clamps negative pressures and moves the particles
        solved.update(p_raw=sim.state.p.to_numpy(), surf=ppe.surface.to_numpy(),
                      active=ppe.active.to_numpy(), n=sim.state.n.to_numpy(), rhs=ppe.rhs.to_numpy())
        return info

    def removed_step(dt=None, timer=None):
        # the kinds, positions and velocities before the step: the removed particles' last
        # state (p and n are not needed here)
        kind0, x0, v0 = sim.state.kind.to_numpy(), sim.state.x.to_numpy(), sim.state.v.to_numpy()
        info = step(dt, timer)
        if info.removed:
            kind = sim.state.kind.to_numpy()
            walls = x0[kind0 == WALL]
            for i in np.where((kind0 == FLUID) & (kind == REMOVED))[0]:
                x, v = x0[i], v0[i]
                gap = np.linalg.norm(walls - x, axis=1).min() / p.l0
                print(f"step {sim.steps} t {sim.time:.5f} removed {i} at ({','.join(f'{c:.4f}' for c in x)}) "
                      f"u ({','.join(f'{c:+.3f}' for c in v)}) m/s, |u|/s {np.linalg.norm(v) / scale:.3f}, "
                      f"nearest wall particle {gap:.2f} l0", flush=True)
        return info

    def traced_step(dt=None, timer=None):
        info = step(dt, timer)
        if sim.time < args.t_from:
            return info
        st = sim.state.to_numpy()
        kind, x, v, pr = st["kind"], st["x"], st["v"], st["p"]
        fluid = np.where(kind == FLUID)[0]
        if args.particle is not None:
            picks = [args.particle]
        else:
            picks = fluid[np.argsort(-np.linalg.norm(v[fluid], axis=1))][:args.top]
        for i in picks:
            d = np.linalg.norm(x - x[i], axis=1)
            near = (d < p.re_nd) & (d > 0) & (kind != REMOVED)
            nf = np.where(near & (kind == FLUID))[0]
            nw = int((near & (kind != FLUID)).sum())
            nb_p = solved["p_raw"][nf].mean() if len(nf) else 0.0
            pos = ",".join(f"{c:.4f}" for c in x[i])
            print(f"step {sim.steps} t {sim.time:.5f} dt {info.dt:.2e} i {i} x ({pos}) "
                  f"u/s {np.linalg.norm(v[i]) / scale:.3f} n*/n0 {solved['n'][i] / p.n0_nd:.3f} "
                  f"surf {solved['surf'][i]} act {solved['active'][i]} p_raw {solved['p_raw'][i]:.0f} "
                  f"p {pr[i]:.0f} rhs {solved['rhs'][i]:.3g} nf {len(nf)} nw {nw} "
                  f"nb_p_raw {nb_p:.0f} nb_surf {int(solved['surf'][nf].sum())}/{len(nf)}", flush=True)
        return info

    if args.removed:
        sim.step = removed_step
    else:
        sim._solve, sim.step = traced_solve, traced_step
    summ = run.execute()
    print(summ["status"], summ["warnings"])


if __name__ == "__main__":
    main()
