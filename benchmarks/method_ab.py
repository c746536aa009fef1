"""Step time of the package default method against the previous default on one case, same
process, alternating (the only comparison this VM's 2x run-to-run swings allow).

    python benchmarks/method_ab.py [--l0 0.005] [--steps 30] [--warmup 5] [--rounds 2]
                                   [--also KEY=VALUE ...]

Case: ``bench``'s mpsbasic_2d (MPS-Basic's dam break and dt) at ``--l0``, its numerics but
the method of each row:

* previous: pnd source (gamma 0.2), standard gradients, guard 1e-3, collision 0.5 l0, no
  shifting, no scan cone;
* default: the package default (solver/settings.py: mixed source, corrected divergence and
  force, guard 0.99, dynamic collision, walls at 0.8 l0, shifting with A = 0.5, the scan cone
  on the free surface).

* with ``--also``: a third row, the default with those [numerics] values (e.g.
  ``--also surface_cone=false`` for the default before the scan cone).

Prints ms/step and CG iterations per step for every round, then the ratios of the means.
"""
import argparse

from taichi_mps import backend

PREVIOUS = dict(source="pnd", gamma=0.2, source_gradient="standard", pressure_gradient="standard",
                collision_model="koshizuka", collision_ratio=0.5, guard=1e-3, shifting=False, shifting_coefficient=2.0,
                surface_cone=False)


def main():
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("--l0", type=float, default=0.005)
    a.add_argument("--steps", type=int, default=30)
    a.add_argument("--warmup", type=int, default=5)
    a.add_argument("--rounds", type=int, default=2)
    a.add_argument("--also", action="append", default=[], metavar="KEY=VALUE",
                   help="a third row: the default with these [numerics] values")
    args = a.parse_args()
    backend.init(arch="cpu", precision="f64", quiet=True)
    from taichi_mps.app import bench
    from taichi_mps.scene.schema import parse_override
    from taichi_mps.solver.settings import Numerics

    default = {k: getattr(Numerics(), k) for k in PREVIOUS}
    dt = {0.025: 1e-3, 0.01: 4e-4, 0.005: 2e-4, 0.0025: 1e-4}.get(args.l0, 1e-3 * args.l0 / 0.025)

    def case(method):
        base = bench.mpsbasic(args.l0, dt)

        def make():
            x, kind, p, lo, hi = base()
            return x, kind, p.with_(**method), lo, hi
        return bench.Case("mpsbasic_2d", args.l0, make)

    rows = [("previous", PREVIOUS), ("default", default)]
    if args.also:
        also = dict(default)
        for kv in args.also:
            (k,), v = parse_override(kv)  # the values of --set: TOML literals, bare words strings
            also[Numerics.__dataclass_fields__[k].metadata.get("param") or k] = v
        rows.append(("also", also))
    ms = {name: [] for name, _ in rows}
    for r in range(args.rounds):
        for name, method in rows:
            out = bench.run_case(case(method), args.steps, args.warmup)
            ms[name].append(out["ms_per_step"])
            print(f"round {r + 1} {name:8s} {out['particles']} particles  {out['ms_per_step']:.2f} ms/step  "
                  f"{out['cg_iterations_mean']:.1f} CG it/step")
    mean = {k: sum(v) / len(v) for k, v in ms.items()}
    for name in ms:
        if name != "previous":
            print(f"{name} / previous: {mean[name] / mean['previous']:.2f}x "
                  f"({mean[name]:.2f} / {mean['previous']:.2f} ms/step)")


if __name__ == "__main__":
    main()
