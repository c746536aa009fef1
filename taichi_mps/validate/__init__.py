"""``python -m taichi_mps validate [gradient|hydrostatic|lobovsky|all] [--quick]``.

Writes ``renders/validation/<case>/report.md`` (tables, plots, CSVs) and prints the
headline tables.  See each module for what it reproduces.
"""
import os
import sys

CASES = ("gradient", "hydrostatic", "lobovsky", "all")


def main(argv):
    from .. import backend
    from ..cli import _Parser, _backend_args

    p = _Parser(prog="python -m taichi_mps validate", description="Regenerate the validation reports.")
    p.add_argument("case", nargs="?", default="all", choices=CASES)
    p.add_argument("--quick", action="store_true", help="coarse, short versions (minutes)")
    p.add_argument("--out", default=os.path.join("renders", "validation"))
    p.add_argument("--only", action="append", choices=("2D", "3D"), help="hydrostatic: one tank only")
    p.add_argument("--reuse", action="store_true",
                   help="hydrostatic, lobovsky: read finished runs with the same configuration instead of rerunning")
    _backend_args(p)
    a = p.parse_args(argv)
    backend.init(arch=a.arch, precision=a.precision)
    todo = ("gradient", "hydrostatic", "lobovsky") if a.case == "all" else (a.case,)
    for case in todo:
        out = os.path.join(a.out, case)
        if case == "gradient":
            from . import gradient as m

            rep, _ = m.run(out, quick=a.quick)
        elif case == "hydrostatic":
            from . import hydrostatic as m

            rep, _ = m.run(out, quick=a.quick, only=a.only, reuse=a.reuse)
        else:
            from . import lobovsky as m

            rep, _ = m.run(out, quick=a.quick, reuse=a.reuse)
        print(rep.markdown())
        print(f"[{case}] report: {os.path.join(out, 'report.md')}", file=sys.stderr)
    return 0
