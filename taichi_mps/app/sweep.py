"""``python -m taichi_mps sweep SCENE --vary KEY=V1,V2 [--vary ...] [--zip] [--jobs N |
--scheduler ADDRESS] [--out DIR] [--resume] [run options]``: many runs of one scene.

The Cartesian product of the ``--vary`` values (``--zip``: element-wise) gives one ordinary run
each, in ``DIR/<key>=<value>_...`` (the same outputs as ``run``), and ``DIR/sweep.csv`` /
``DIR/sweep.json`` (one row per run, :data:`BASE_COLUMNS` then per-probe and reference
figures, see :func:`row_of`) and ``DIR/plots/`` (every probe across the sweep; the reference
errors against each numeric varied key on log-log axes with the observed order).

Every run is its own ``python -m taichi_mps`` process with its own Taichi runtime (and its own
session, so that a Ctrl-C reaches the sweep, which passes it on once). Locally a pool of
``--jobs`` of them (default: cores / ``--threads-per-run``); with ``--scheduler
tcp://HOST:PORT`` each run is one task of a Dask distributed cluster (workers need
taichi_mps installed and ``--out`` on a path every worker can reach).  Failed, diverged and
interrupted runs are recorded with their status and never stop the sweep; ``--resume`` skips
finished runs and resumes interrupted ones from their checkpoints.  Every combination is
checked (scene keys, values, particle count) before anything runs: a bad one fails the sweep
with its combination named, exit 2.
"""
import argparse
import csv
import io
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time

from ..errors import SceneError, UsageError
from ..io.atomic import write_json, write_text
from .args import Interrupted, Parser, backend_args, positive
from .rundir import check_folder_name

# the first columns of sweep.csv, in order; then one column per varied key (its value), then
# per probe <probe>_final, <probe>_mean, <probe>_min, <probe>_max (and <probe>_ref_error,
# (mean - reference)/reference, where the probe declares a reference), then ref_<figure> for
# the reference errors of a scene with measured data (taichi_mps.validate.references)
BASE_COLUMNS = ("run", "status", "exit_code", "wall_time_s", "particle_steps_per_s", "steps", "simulated_time",
                "energy_growth_max", "speed_ratio_max", "removed_particles", "reason")
FINISHED = ("completed", "completed_with_warnings", "diverged", "failed")
_STOP = threading.Event()
_CHILDREN = set()
_LOCK = threading.Lock()


def split_values(text):
    """'0.01,0.005' -> ['0.01', '0.005']; commas inside [...] or quotes do not split."""
    out, depth, cur, quote = [], 0, "", None
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        cur += ch
    out.append(cur)
    return [v.strip() for v in out if v.strip()]


def parse_vary(text):
    if "=" not in text:
        raise UsageError(f"--vary {text}: expected KEY.PATH=V1,V2,...")
    key, raw = text.split("=", 1)
    values = split_values(raw)
    if not key.strip() or not values:
        raise UsageError(f"--vary {text}: expected KEY.PATH=V1,V2,...")
    return key.strip(), values


def combinations(varies, zipped=False):
    """[[(key, value text), ...], ...]: the Cartesian product, or element-wise with ``zipped``."""
    if not varies:
        return [[]]
    if zipped:
        n = {len(v) for _, v in varies}
        if len(n) != 1:
            raise UsageError("--zip: every --vary needs the same number of values "
                             f"({', '.join(f'{k}: {len(v)}' for k, v in varies)})")
        return [[(k, v[i]) for k, v in varies] for i in range(n.pop())]
    out = [[]]
    for k, vals in varies:
        out = [c + [(k, v)] for c in out for v in vals]
    return out


def run_name(combo):
    """'l0=0.01_source=pnd' (last key parts; the whole key where two share a last part)."""
    lasts = [k.split(".")[-1] for k, _ in combo]
    parts = []
    for (k, v), last in zip(combo, lasts):
        name = last if lasts.count(last) == 1 else k.replace(".", "-")
        safe = "".join(c if c.isalnum() or c in "-.+" else "-" for c in v.strip("\"'"))
        parts.append(f"{name}={safe}")
    return "_".join(parts) or "base"


def check_combinations(scene_path, base_sets, combos):
    """Load and check every combination's scene (keys, values, counts) before anything runs."""
    from ..scene.build import check_geometry, check_probes, count_particles, solver_params
    from ..scene.schema import load_scene

    scenes = []
    for combo in combos:
        sets = base_sets + [f"{k}={v}" for k, v in combo]
        try:
            sc = load_scene(scene_path, sets)
            solver_params(sc)
            count_particles(sc)
            check_geometry(sc)
            check_probes(sc)
        except SceneError as exc:
            label = ", ".join(f"{k}={v}" for k, v in combo) or "the base scene"
            raise SceneError(f"sweep combination {label}: {exc}") from None
        scenes.append(sc)
    return scenes


# ---- one run (also what a Dask worker executes: plain data in, plain data out) -------------
def run_one(job):
    """Run (or skip, or resume) one combination as a subprocess; its record."""
    out = job["out"]
    summ_path = os.path.join(out, "summary.json")
    prior = _read_json(summ_path)
    args = [sys.executable, "-m", "taichi_mps", job["scene"], "--out", out, "--quiet"] + \
        ([] if job.get("render") else ["--no-render"]) + job["args"]
    # a run made with other settings (another --set or --end-time) is not this sweep's: run it again
    same = prior is not None and (job.get("config") is None or _normal(prior.get("config")) == job["config"])
    if job["resume"] and same and prior.get("status") in FINISHED:
        return dict(job, record=prior, exit_code=prior.get("exit_status"), skipped=True)
    if job["resume"] and same and prior.get("status") == "interrupted" and \
            os.path.isdir(os.path.join(out, "checkpoints")):
        args += ["--resume", out]
    else:
        args += ["--overwrite"]
    env = dict(os.environ, **job.get("env", {}))
    if _STOP.is_set():
        return dict(job, record=prior, exit_code=None, skipped=True)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    with _LOCK:
        _CHILDREN.add(proc)
    try:
        _, err = proc.communicate()
    finally:
        with _LOCK:
            _CHILDREN.discard(proc)
    record = _read_json(summ_path)
    return dict(job, record=record, exit_code=proc.returncode, skipped=False, stderr=(err or "")[-2000:])


def _normal(config):
    """A resolved configuration as summary.json holds it (JSON types), for comparison."""
    return json.loads(json.dumps(config, default=str))


def _read_json(path):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _stop_children(signum=signal.SIGINT):
    _STOP.set()
    with _LOCK:
        for p in list(_CHILDREN):
            if p.poll() is None:
                try:
                    p.send_signal(signum)
                except OSError:
                    pass


# ---- the table ---------------------------------------------------------------------------
def _last_line(result):
    """The message of a run that failed before writing its summary (bad input: exit 2)."""
    if result.get("exit_code") in (None, 0):
        return ""
    lines = [ln.strip() for ln in (result.get("stderr") or "").splitlines() if ln.strip()]
    return lines[-1][len("error: "):] if lines and lines[-1].startswith("error: ") else (lines[-1] if lines else "")


def row_of(result, combo, scene):
    """One sweep.csv row: the base columns, the varied values, probe and reference figures."""
    from ..io import probes_csv
    from ..validate.references import errors

    rec = result.get("record") or {}
    row = {"run": os.path.basename(result["out"]),
           "status": rec.get("status", "failed" if result.get("exit_code") not in (None, 0) else "not run"),
           "exit_code": result.get("exit_code"), "wall_time_s": rec.get("wall_time_s"),
           "particle_steps_per_s": rec.get("particle_steps_per_s"), "steps": rec.get("steps"),
           "simulated_time": rec.get("simulated_time"),
           "energy_growth_max": (rec.get("energy") or {}).get("max_growth"),
           "speed_ratio_max": (rec.get("energy") or {}).get("max_speed_ratio"),
           "removed_particles": rec.get("removed_particles"), "reason": rec.get("reason") or _last_line(result)}
    for k, v in combo:
        row[k] = v
    try:
        cols = probes_csv.read(os.path.join(result["out"], "probes.csv"))
    except (OSError, ValueError):
        cols = {}
    refs = {p.name: p.reference for p in scene.probe}
    for p in scene.probe:
        vals = [v for v in cols.get(p.name, []) if v == v]
        if not vals:
            continue
        mean = float(sum(vals) / len(vals))
        row.update({f"{p.name}_final": vals[-1], f"{p.name}_mean": mean, f"{p.name}_min": min(vals),
                    f"{p.name}_max": max(vals)})
        if refs[p.name]:
            row[f"{p.name}_ref_error"] = (mean - refs[p.name]) / refs[p.name]
    for k, v in errors(scene.name, scene, cols).items():
        row[f"ref_{k}"] = v
    return row


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if v != v else repr(v)
    return str(v)


def write_table(out_dir, rows, varied, meta):
    cols = list(BASE_COLUMNS) + list(varied)
    for r in rows:
        cols += [c for c in r if c not in cols]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")  # a varied value with a comma or a quote stays one cell
    w.writerow(cols)
    w.writerows([_fmt(r.get(c)) for c in cols] for r in rows)
    write_text(os.path.join(out_dir, "sweep.csv"), out.getvalue())
    write_json(os.path.join(out_dir, "sweep.json"), dict(meta, columns=cols, runs=rows))
    return cols


# ---- plots -----------------------------------------------------------------------------------
def observed_order(x, e):
    """Slope of log|e| against log x by least squares (NaN with fewer than 2 usable points)."""
    pts = [(math.log(a), math.log(abs(b))) for a, b in zip(x, e)
           if a is not None and b is not None and a > 0 and b == b and b != 0]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx > 0 else float("nan")


def plot_sweep(out_dir, rows, varied, scene):
    """Probes across the sweep and the convergence of the reference errors; returns
    {varied key: {error: observed order}}; no plots without matplotlib."""
    from ..io import probes_csv
    from ..render.plots import PlotsUnavailable

    numeric = []
    for k in varied:
        try:
            [float(r[k]) for r in rows]
            numeric.append(k)
        except (TypeError, ValueError):
            pass
    errs = sorted({c for r in rows for c in r if c.startswith("ref_") or c.endswith("_ref_error")})
    orders = {k: {e: observed_order([float(r[k]) for r in rows], [r.get(e) for r in rows]) for e in errs}
              for k in numeric}
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return orders, PlotsUnavailable("sweep plots need matplotlib: pip install 'taichi_mps[plot]'")
    folder = os.path.join(out_dir, "plots")
    os.makedirs(folder, exist_ok=True)
    series = {}
    for r in rows:
        try:
            series[r["run"]] = probes_csv.read(os.path.join(out_dir, r["run"], "probes.csv"))
        except (OSError, ValueError):
            pass
    for p in scene.probe:
        fig, ax = plt.subplots(figsize=(7, 3.8), dpi=110)
        for run, cols in series.items():
            if p.name in cols:
                ax.plot(cols["t"], cols[p.name], lw=1.1, label=run)
        if p.reference is not None:
            ax.axhline(p.reference, color="k", ls="--", lw=0.8, label="reference")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{p.name} ({p.kind})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(folder, f"probe_{p.name}.png"))
        plt.close(fig)
    for k in numeric:
        if not errs:
            break
        fig, ax = plt.subplots(figsize=(6.5, 4.5), dpi=110)
        x = [float(r[k]) for r in rows]
        for e in errs:
            pts = sorted((a, abs(r.get(e))) for a, r in zip(x, rows) if r.get(e) is not None and r.get(e) == r.get(e))
            if len(pts) < 1:
                continue
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"{e} (order {orders[k][e]:.2f})")
        ax.set_xlabel(k)
        ax.set_ylabel("|error|")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(folder, f"convergence_{k.replace('.', '-')}.png"))
        plt.close(fig)
    return orders, None


# ---- the command -------------------------------------------------------------------------------
def main(argv):
    p = Parser(prog="python -m taichi_mps sweep", description="Run a scene over a set of values.")
    p.add_argument("scene", help="scene file or shipped scene name")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...", help="values of one scene key")
    p.add_argument("--zip", action="store_true", help="combine the --vary lists element-wise, not as a product")
    p.add_argument("--jobs", type=int, default=None, help="runs at once on this machine (default cores / threads per run)")
    p.add_argument("--threads-per-run", type=int, default=None,
                   help="CPU threads of each run (default: cores / jobs, at least 1)")
    p.add_argument("--scheduler", default=None, type=scheduler_address,
                   help="tcp://HOST:PORT of a Dask distributed scheduler")
    p.add_argument("--out", default=None, help="sweep folder (default renders/sweep_<scene>)")
    p.add_argument("--resume", action="store_true", help="skip finished runs, resume interrupted ones")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene key for every run")
    p.add_argument("--end-time", type=positive, default=None, help="simulated seconds (overrides run.end_time)")
    p.add_argument("--render", action="store_true", help="frames and a video in every run (off by default)")
    p.add_argument("--no-render", action="store_true", help="no frames and no video (a sweep's default)")
    p.add_argument("--quiet", action="store_true", help="only warnings, failures and the final line")
    backend_args(p)
    a = p.parse_args(argv)
    if a.render and a.no_render:
        raise UsageError("--render and --no-render: give one of them")
    from .. import backend
    from ..scene.catalog import resolve_scene

    # before anything is written; "gpu" resolves only in the runs, whose own check fails them
    backend.check_supported(a.arch)

    scene_path = os.path.abspath(str(resolve_scene(a.scene)))
    varied = [parse_vary(v) for v in a.vary]
    keys = [k for k, _ in varied]
    if len(set(keys)) != len(keys):
        raise UsageError("--vary: a key is given twice")
    combos = combinations(varied, a.zip)
    if a.end_time is not None:
        a.set.append(f"run.end_time={a.end_time}")
    scenes = check_combinations(scene_path, list(a.set), combos)
    names = [run_name(c) for c in combos]
    if len(set(names)) != len(names):
        raise UsageError("--vary: two combinations give the same run name: " + ", ".join(sorted(names)))
    out_dir = os.path.abspath(a.out or os.path.join("renders", f"sweep_{scenes[0].name}"))
    for n in names:   # a path the file system cannot hold is refused before anything is made
        check_folder_name(os.path.join(out_dir, n), "--out")
    if os.path.exists(os.path.join(out_dir, "sweep.csv")) and not a.resume:
        raise UsageError(f"{out_dir} already holds a sweep; pass --resume to continue it or --out elsewhere")
    cores = os.cpu_count() or 1
    if a.jobs is not None and a.jobs < 1:
        raise UsageError(f"--jobs {a.jobs}: expected at least 1")
    if a.threads_per_run is not None and a.threads_per_run < 1:
        raise UsageError(f"--threads-per-run {a.threads_per_run}: expected at least 1")
    threads = a.threads_per_run or max(1, cores // (a.jobs or min(cores, len(combos))))
    jobs = a.jobs or max(1, min(len(combos), cores // threads))
    # Taichi reads TI_CPU_MAX_NUM_THREADS; on a cluster the workers' cores are unknown here,
    # so only an explicit --threads-per-run is passed on
    local = a.scheduler is None
    env = {"TI_CPU_MAX_NUM_THREADS": str(threads)} if a.arch == "cpu" and (local or a.threads_per_run) else {}
    # the cluster is reached before anything is written: a failed connection leaves no folders
    client = None if local else connect(a.scheduler)
    os.makedirs(out_dir, exist_ok=True)
    base_args = ["--arch", a.arch, "--precision", a.precision]
    for s in a.set:
        base_args += ["--set", s]
    from ..scene.schema import scene_to_dict

    work = [{"scene": scene_path, "out": os.path.join(out_dir, n), "resume": a.resume, "env": env, "render": a.render,
             "config": _normal(scene_to_dict(sc)),
             "args": base_args + sum((["--set", f"{k}={v}"] for k, v in c), [])}
            for n, c, sc in zip(names, combos, scenes)]
    meta = {"scene": scene_path, "varied": keys, "zip": a.zip, "jobs": jobs, "threads_per_run": threads,
            "scheduler": a.scheduler, "arch": a.arch, "precision": a.precision, "set": a.set}
    if not a.quiet:
        print(f"sweep: {len(work)} runs of {scenes[0].name} in {out_dir}"
              + (f" on {a.scheduler}" if a.scheduler else f", {jobs} at a time, {threads} thread(s) each"),
              file=sys.stderr, flush=True)
    t0 = time.time()
    results = [None] * len(work)
    interrupted = _execute(work, results, jobs, client)
    meta["wall_time_s"] = time.time() - t0
    rows = [row_of(r if r is not None else dict(w, record=_read_json(os.path.join(w["out"], "summary.json")),
                                                  exit_code=None), c, sc)
            for r, w, c, sc in zip(results, work, combos, scenes)]
    orders, warn = plot_sweep(out_dir, rows, keys, scenes[0])
    meta["observed_order"] = orders
    write_table(out_dir, rows, keys, meta)
    for r in rows:
        if a.quiet and r["status"] in ("completed", "completed_with_warnings"):
            continue
        print(f"  {r['run']}: {r['status']}" + (f", {r['wall_time_s']:.1f} s" if r.get("wall_time_s") else ""),
              file=sys.stderr)
    if warn is not None:
        print(f"warning: {warn}", file=sys.stderr)
    print(f"sweep: {meta['wall_time_s']:.1f} s; {os.path.join(out_dir, 'sweep.csv')}", file=sys.stderr)
    if interrupted:
        return 128 + signal.SIGINT
    return 0 if all(r["status"] in ("completed", "completed_with_warnings") for r in rows) else 3


_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")
CONNECT_TIMEOUT_S = 20.0


def scheduler_address(text):
    """``--scheduler``: a Dask scheduler's address, PROTOCOL://HOST:PORT."""
    m = _ADDRESS.match(text.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected tcp://HOST:PORT, the address a Dask scheduler "
                                         f"prints at its start (tls://, ws://, wss://, ucx:// also)")
    return text.strip()


def connect(address, timeout=CONNECT_TIMEOUT_S):
    """A Dask ``Client`` of the scheduler at ``address``, or :class:`UsageError` within
    ``timeout`` seconds: no scheduler, a server that is not one (or never answers)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask's distributed scheduler: pip install 'taichi_mps[sweep]'") from None
    box = {}

    def attempt():
        try:
            box["client"] = Client(address, timeout=f"{timeout:g}s")
        except BaseException as exc:  # noqa: BLE001 - reported below; a non-Dask server's bytes can be anything
            box["error"] = exc

    # Client's own timeout covers the TCP connection, not a server that accepts and stays
    # silent: the attempt runs in a daemon thread that is abandoned at the deadline
    th = threading.Thread(target=attempt, name="dask-connect", daemon=True)
    th.start()
    th.join(timeout + 5.0)
    if "client" in box:
        return box["client"]
    why = (f"no answer within {timeout + 5.0:g} s" if th.is_alive() else
           f"{type(box['error']).__name__}: {str(box['error']).splitlines()[0][:200] if str(box['error']) else ''}")
    raise UsageError(f"--scheduler {address}: cannot connect to a Dask scheduler ({why}); is a scheduler "
                     f"('dask scheduler') running there and reachable?")


def _execute(work, results, jobs, client):
    """Run the jobs (results filled in place); True if the sweep was interrupted."""
    _STOP.clear()
    if client is not None:
        from dask.distributed import as_completed

        futures = {client.submit(run_one, w, pure=False): i for i, w in enumerate(work)}
        try:
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
        except (KeyboardInterrupt, Interrupted):
            # runs already on a worker finish there; the rest are cancelled
            client.cancel(list(futures))
            return True
        finally:
            client.close()
        return False
    from concurrent.futures import ThreadPoolExecutor, wait

    pool = ThreadPoolExecutor(max_workers=jobs)
    futures = {pool.submit(run_one, w): i for i, w in enumerate(work)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2)
            for f in done:
                results[futures[f]] = f.result()
    except (KeyboardInterrupt, Interrupted):
        _stop_children()
        for f, i in futures.items():
            try:
                results[i] = f.result()
            except Exception:  # noqa: BLE001 - recorded from its folder below
                pass
        return True
    finally:
        pool.shutdown(wait=True)
    return False
