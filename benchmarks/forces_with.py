"""``validate forces`` (its cases, reading and report) with other [numerics] values on every case:
the loads of a candidate method beside the default's.

    python benchmarks/forces_with.py OUT_DIR --set numerics.KEY=VALUE [--set ...] [--quick]

Writes OUT_DIR/report.md as ``python -m taichi_mps validate forces --out OUT_DIR`` does, and
prints its table.  README: Validation, "Loads on solids" (the candidate X's loads).
"""
import argparse

from taichi_mps import backend


def main():
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("out")
    a.add_argument("--set", dest="overrides", action="append", default=[], metavar="numerics.KEY=VALUE")
    a.add_argument("--quick", action="store_true")
    args = a.parse_args()
    from taichi_mps.scene.schema import parse_override

    numerics = {}
    for text in args.overrides:
        keys, value = parse_override(text)
        if len(keys) != 2 or keys[0] != "numerics":
            a.error(f"--set {text}: only numerics.KEY=VALUE")
        numerics[keys[1]] = value
    backend.init(arch="cpu", precision="f64", quiet=True)
    from taichi_mps.app.runner import run_quiet
    from taichi_mps.validate import forces

    rep, _ = forces.run(args.out, run_quiet, quick=args.quick, numerics=numerics)
    print(rep.markdown())


if __name__ == "__main__":
    main()
