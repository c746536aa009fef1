"""``python -m taichi_mps validate [gradient|onset|hydrostatic|lobovsky|dambreak|spheric2|forces|sloshing|sway|wavemaker|all] [--quick]``.

The front end of :mod:`taichi_mps.validate` (which runs no argument parsing itself).
Writes ``renders/validation/<case>/report.md`` (tables, plots, CSVs), prints the headline
tables, and writes ``renders/validation/README.md``: the one table of results, a line per
headline figure of each case (:mod:`taichi_mps.validate.summary`).  See each module for what
it reproduces.
"""
import os
import sys

from .. import backend
from .args import Parser, backend_args, positive
from ..solver.methods import NAMES as METHODS
from .runner import run_quiet

CASES = ("gradient", "onset", "hydrostatic", "lobovsky", "dambreak", "spheric2", "forces", "sloshing", "sway", "wavemaker",
         "all")
CASES_HELP = ("gradient: the corrected gradient on linear and smooth fields (seed paper §4(1)); onset: a "
              "released column against potential flow; hydrostatic: still tanks, the named methods (§4(2)); "
              "lobovsky: Lobovsky et al. (2014) gauges and sensors; dambreak: the surge front against Martin & "
              "Moyce (1952); spheric2: SPHERIC test 2 (Kleefsman et al. 2005); forces: loads on solids against "
              "hydrostatics; sloshing: a free standing wave against linear theory, with its energy per term; sway: a "
              "tank swayed from rest against linear modal theory; wavemaker: a piston's waves against Biesel's "
              "transfer function and linear dispersion, and the sponge's reflection; all: every case (default)")


def spacings(text):
    """``--l0-3d``'s value: comma-separated positive lattice spacings [m]."""
    return tuple(positive(v.strip()) for v in text.split(","))


def _init_worker(arch, precision, threads):
    kw = {"cpu_max_num_threads": threads} if arch == "cpu" else {}
    backend.init(arch=arch, precision=precision, quiet=True, **kw)


def _run_planned(item):
    from ..validate.runs import reusable

    scene, folder, reuse, ignore = item
    if reusable(scene, folder, reuse, ignore) is None:
        run_quiet(scene, folder)
    return folder


def prefetch(planned, jobs, arch, precision, reuse=False, ignore=("source_path",)):
    """Run the (scene, folder) pairs ``jobs`` at a time, each in a spawned process with its own
    Taichi runtime (cores / jobs CPU threads each); the harness then reads them back.  With
    ``reuse``, as the harness's own :func:`~taichi_mps.validate.runs.run_scene` does (``ignore``:
    the harness's configuration keys left out of the comparison)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    threads = max(1, (os.cpu_count() or 1) // jobs)
    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(arch, precision, threads)) as ex:
        for folder in ex.map(_run_planned, [(sc, d, reuse, ignore) for sc, d in planned]):
            print(f"[validate] ran {folder}", file=sys.stderr)


def numerics_sets(p, sets, method):
    """``--set`` values (numerics keys only: the method under test) and ``--method`` as scene
    overrides; the harness labels them in its report."""
    from ..errors import SceneError
    from ..scene.schema import parse_override

    out = []
    for item in sets:
        try:
            keys, _ = parse_override(item)
        except SceneError as exc:
            p.error(str(exc))
        if len(keys) != 2 or keys[0] != "numerics":
            p.error(f"--set {item}: validate takes numerics.KEY=VALUE only (the method under test)")
        out.append(item)
    if method:
        out.append(f"numerics.method={method}")
    return out


def main(argv):
    p = Parser(prog="python -m taichi_mps validate", description="Regenerate the validation reports.")
    p.add_argument("case", nargs="?", default="all", choices=CASES, help=CASES_HELP)
    p.add_argument("--quick", action="store_true", help="coarse, short versions (minutes)")
    p.add_argument("--out", default=os.path.join("renders", "validation"),
                   help="folder of the reports and the results table (default renders/validation)")
    p.add_argument("--only", action="append", choices=("2D", "3D"), help="hydrostatic: one tank only")
    p.add_argument("--jobs", type=int, default=1,
                   help="lobovsky, spheric2 (and all): runs of their resolution studies at once, each in its own process")
    p.add_argument("--reuse", action="store_true",
                   help="hydrostatic, lobovsky, dambreak, spheric2, wavemaker: read finished runs with the same configuration instead of rerunning")
    p.add_argument("--l0-3d", type=spacings, default=(), metavar="L0[,L0...]",
                   help="spheric2 (and all): also run the 3D case at these lattice spacings [m], e.g. 0.025 "
                        "(42k fluid particles, 96 min to 6 s on two CPU cores); the report compares each with the "
                        "experiment and times the coarser runs' events against the finest")
    p.add_argument("--realisations", type=int, default=0, metavar="N",
                   help="lobovsky, spheric2 (and all): also run the default N times per l0 (lobovsky: the gauge "
                        "study; spheric2: the first-impact study), each with its fluid moved by up to 1e-4 l0 "
                        "(particles.jitter, seeds 1..N), and table the impact's spread")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="numerics.KEY=VALUE",
                   help="every run with this [numerics] value (repeatable; not gradient, onset, hydrostatic)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="every run with this numerics.method preset (as --set numerics.method=NAME)")
    backend_args(p)
    a = p.parse_args(argv)
    sets = numerics_sets(p, a.sets, a.method)
    if sets and a.case in ("gradient", "onset", "hydrostatic"):
        p.error(f"--set and --method apply to lobovsky, dambreak, spheric2, forces, sloshing, sway, wavemaker (and all), "
                f"not to {a.case} "
                f"(it compares the presets itself)")
    if a.realisations < 0:
        p.error(f"--realisations {a.realisations}: expected 0 or more")
    if a.realisations and a.case not in ("lobovsky", "spheric2", "all"):
        p.error(f"--realisations applies to lobovsky, spheric2 (and all), not to {a.case}")
    if a.case == "all" and sets:
        print("[validate] --set/--method: gradient, onset and hydrostatic compare their own presets",
              file=sys.stderr)
    if a.jobs < 1:
        p.error(f"--jobs {a.jobs}: expected at least 1")
    if a.l0_3d and a.case not in ("spheric2", "all"):
        p.error(f"--l0-3d applies to spheric2 (and all), not to {a.case}")
    if sets and a.case in ("sloshing", "sway"):
        from ..errors import SceneError
        from ..validate.sloshing import params_for

        try:
            params_for(2, 0.01, _as_numerics(sets))
        except SceneError as exc:
            p.error(str(exc))
    backend.init(arch=a.arch, precision=a.precision)
    from ..validate import summary

    todo = CASES[:-1] if a.case == "all" else (a.case,)
    table = {}
    for case in todo:
        out = os.path.join(a.out, case)
        if case == "gradient":
            from ..validate import gradient as m

            rep, res = m.run(out, quick=a.quick)
        elif case == "onset":
            from ..validate import onset as m

            rep, res = m.run(out, quick=a.quick)
        elif case == "hydrostatic":
            from ..validate import hydrostatic as m

            rep, res = m.run(out, run_quiet, quick=a.quick, only=a.only, reuse=a.reuse)
        elif case == "lobovsky":
            from ..validate import lobovsky as m

            if a.jobs > 1:
                prefetch([(sc, d) for _, _, sc, d in m.planned_runs(out, quick=a.quick, realisations=a.realisations,
                                                                    sets=sets)],
                         a.jobs, a.arch, a.precision, a.reuse, m.REUSE_IGNORE)
            rep, res = m.run(out, run_quiet, quick=a.quick, reuse=a.reuse or a.jobs > 1, realisations=a.realisations,
                           sets=sets)
        elif case == "dambreak":
            from ..validate import dambreak as m

            rep, res = m.run(out, run_quiet, quick=a.quick, reuse=a.reuse, sets=sets)
        elif case == "spheric2":
            from ..validate import spheric2 as m

            if a.jobs > 1:
                prefetch([(sc, d) for _, _, sc, d in m.planned_runs(out, quick=a.quick, l0_3d=a.l0_3d,
                                                                    realisations=a.realisations, sets=sets)],
                         a.jobs, a.arch, a.precision, a.reuse, m.REUSE_IGNORE)
            rep, res = m.run(out, run_quiet, quick=a.quick, reuse=a.reuse or a.jobs > 1, l0_3d=a.l0_3d,
                           realisations=a.realisations, sets=sets)
        elif case == "forces":
            from ..validate import forces as m

            rep, res = m.run(out, run_quiet, quick=a.quick, numerics=_as_numerics(sets))
        elif case == "sloshing":
            from ..validate import sloshing as m

            rep, res = m.run(out, quick=a.quick, numerics=_as_numerics(sets))
        elif case == "sway":
            from ..validate import sway as m

            rep, res = m.run(out, quick=a.quick, numerics=_as_numerics(sets))
        else:
            from ..validate import wavemaker as m

            rep, res = m.run(out, run_quiet, quick=a.quick, reuse=a.reuse, numerics=_as_numerics(sets))
        print(rep.markdown())
        print(f"[{case}] report: {os.path.join(out, 'report.md')}", file=sys.stderr)
        table[case] = summary.rows(case, m.headline(res), a.quick) if not sets else []
    if not sets:  # the table is the default method's
        print(f"[validate] results table: {summary.write(a.out, table, CASES[:-1])}", file=sys.stderr)
    return 0


def _as_numerics(sets):
    """``numerics.KEY=VALUE`` overrides as a [numerics] table."""
    from ..scene.schema import parse_override

    out = {}
    for item in sets:
        keys, value = parse_override(item)
        out[keys[1]] = value
    return out
