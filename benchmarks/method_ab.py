"""Step time of numerics.method presets on one case, same process, alternating (the only
comparison this VM's 2x run-to-run swings allow).

    python benchmarks/method_ab.py [--l0 0.005] [--steps 30] [--warmup 5] [--rounds 2]
                                   [--method classical --method default] [--set KEY=VALUE ...]

Case: ``bench``'s mpsbasic_2d (MPS-Basic's dam break and dt) at ``--l0``, once per preset
(default: classical, then default).  ``--set`` adds a row: the last preset with those
[numerics] values (TOML literals, as ``--set numerics.KEY=VALUE`` of a run).

Prints ms/step and CG iterations per step for every round, then each row's mean against the
first row's.
"""
import argparse

from taichi_mps import backend


def main():
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("--l0", type=float, default=0.005)
    a.add_argument("--steps", type=int, default=30)
    a.add_argument("--warmup", type=int, default=5)
    a.add_argument("--rounds", type=int, default=2)
    a.add_argument("--method", action="append", default=None, help="a numerics.method preset (repeatable)")
    a.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a further row: the last preset with these [numerics] values")
    args = a.parse_args()
    backend.init(arch="cpu", precision="f64", quiet=True)
    from taichi_mps.app import bench

    methods = args.method or ["classical", "default"]
    rows = [(m, bench.Case("mpsbasic_2d", args.l0, m)) for m in methods]
    if args.sets:
        sets = tuple(f"numerics.{kv}" for kv in args.sets)
        rows.append((f"{methods[-1]}+set", bench.Case("mpsbasic_2d", args.l0, methods[-1], sets)))
    ms = {name: [] for name, _ in rows}
    for r in range(args.rounds):
        for name, case in rows:
            out = bench.run_case(case, args.steps, args.warmup)
            ms[name].append(out["ms_per_step"])
            print(f"round {r + 1} {name:16s} {out['particles']} particles  {out['ms_per_step']:.2f} ms/step  "
                  f"{out['cg_iterations_mean']:.1f} CG it/step")
    mean = {k: sum(v) / len(v) for k, v in ms.items()}
    first = rows[0][0]
    for name in ms:
        if name != first:
            print(f"{name} / {first}: {mean[name] / mean[first]:.2f}x ({mean[name]:.2f} / {mean[first]:.2f} ms/step)")


if __name__ == "__main__":
    main()
