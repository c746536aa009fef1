"""``python -m taichi_mps bench``: timing table of fixed benchmark cases.

Each case runs ``--warmup`` steps (absorbing JIT compilation) and then ``--steps`` timed
steps, synchronising the device after every phase to attribute time.  Every case runs once
per ``--method`` (``numerics.method`` presets; default: ``default`` and ``classical``).
Cases, each a shipped scene at a lattice spacing:

* ``mpsbasic_2d`` -- MPS-Basic's dam break (``scenes/mpsbasic_2d.toml``) at l0 = 0.025, 0.01,
  0.005, 0.0025 with MPS-Basic's dt scaled with l0 (1e-3 s at 0.025).
* ``hydrostatic_3d`` -- the shipped 15 m tank at l0 = 0.5 and 0.25 m; ``dam_break_3d`` (the
  shipped SPHERIC test 2 scene) at l0 = 0.05, 0.025 (CPU) and 0.0125, 0.01 (GPU sizes).

``--check T`` runs each selected case and method from t = 0 to T as an ordinary run (every
health check on, energy budget included) instead of timing steps, and prints its status,
whole-run particle-steps/s, largest energy growth and speed: a timed configuration is one
that survives its benchmark (``tests/test_bench.py`` checks mpsbasic_2d at l0 = 0.025).
"""
import argparse
import os
import platform
import resource
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .. import backend
from ..errors import UsageError
from ..solver.methods import NAMES as METHODS
from ..solver.settings import PRECONDITIONERS
from ..solver.simulation import PHASES as STEP_PHASES, Simulation
from .args import Parser, backend_args

# the step's own phases (the simulation marks them; its last, "step", is the whole step), and
# the host's output work, timed here
PHASES = STEP_PHASES[:-1] + ("output",)


@dataclass
class Case:
    name: str
    l0: float
    method: str = "default"
    overrides: tuple = ()   # further scene overrides (``numerics.KEY=VALUE``)

    def scene(self, overrides=()):
        """The case's scene: the shipped scene at l0, with its method and overrides (and
        ``overrides``)."""
        from ..scene.catalog import resolve_scene
        from ..scene.schema import load_scene

        sets = [f"particles.l0={self.l0}", f"numerics.method={self.method}"]
        if self.name == "mpsbasic_2d":
            sets.append(f"numerics.dt={round(1e-3 * self.l0 / 0.025, 12)!r}")  # MPS-Basic's dt, scaled with l0
        return load_scene(resolve_scene(self.name), sets + list(self.overrides) + list(overrides))

    def make(self):
        """(x, kind, params, lo, hi) of the case's scene."""
        from ..scene.build import build

        b = build(self.scene())
        return b.x, b.kind, b.params, b.scene.domain.lo, b.scene.domain.hi


# (case, l0): the rounded SPHERIC geometry needs l0 dividing 0.05 m: 28k and 125k particles on
# the CPU; 0.0125 (~640k) and 0.01 (~1.1M) are the GPU sizes
SIZES = [("mpsbasic_2d", 0.025), ("mpsbasic_2d", 0.01), ("mpsbasic_2d", 0.005), ("mpsbasic_2d", 0.0025),
         ("hydrostatic_3d", 0.5), ("hydrostatic_3d", 0.25),
         ("dam_break_3d", 0.05), ("dam_break_3d", 0.025), ("dam_break_3d", 0.0125), ("dam_break_3d", 0.01)]
CASES = [Case(name, l0) for name, l0 in SIZES]


class PhaseTimer:
    def __init__(self):
        self.totals = {p: 0.0 for p in PHASES}
        self.t = time.perf_counter()

    def reset(self):
        ti.sync()
        self.t = time.perf_counter()

    def __call__(self, phase):
        ti.sync()
        now = time.perf_counter()
        self.totals[phase] += now - self.t
        self.t = now


class LaunchCounter:
    """Counts, while entered, Taichi kernel launches and host accesses to single field elements
    (``f[i]`` read or written from Python: each is a launch of its own on the device).  It wraps
    ``Kernel.__call__`` and the fields' ``__getitem__``/``__setitem__`` of Taichi 1.7; where those
    are missing it counts nothing (``available`` False)."""

    def __init__(self):
        import importlib

        kernel_impl = importlib.import_module("taichi.lang.kernel_impl")
        self._patches = [(kernel_impl.Kernel, "__call__", "launches")]
        for cls in (ti.ScalarField, ti.MatrixField):
            self._patches += [(cls, "__getitem__", "accesses"), (cls, "__setitem__", "accesses")]
        self.available = all(hasattr(c, n) for c, n, _ in self._patches)
        self.counts = {"launches": 0, "accesses": 0}
        self._saved = []

    def __enter__(self):
        if not self.available:
            return self
        for cls, name, what in self._patches:
            orig = getattr(cls, name)
            self._saved.append((cls, name, orig))

            def counted(*args, _orig=orig, _what=what, **kwargs):
                self.counts[_what] += 1
                return _orig(*args, **kwargs)
            setattr(cls, name, counted)
        return self

    def __exit__(self, *exc):
        for cls, name, orig in reversed(self._saved):
            setattr(cls, name, orig)
        self._saved = []


def run_case(case: Case, steps: int, warmup: int, preconditioner=None, skin=None) -> dict:
    x, kind, p, lo, hi = case.make()
    if preconditioner:
        p = p.with_(preconditioner=preconditioner)
    if skin is not None:
        p = p.with_(skin_ratio=skin)
    sim = Simulation(x, kind, p, lo, hi)
    for _ in range(warmup):
        sim.step()
    builds0 = sim.list_builds
    timer = PhaseTimer()
    its = []
    t0 = time.perf_counter()
    timer.reset()
    for _ in range(steps):
        info = sim.step(timer=timer)
        its.append(info.solve.iterations)
    ti.sync()
    wall = time.perf_counter() - t0
    builds = sim.list_builds - builds0
    # launches and host accesses per step, over a few more steps (the counting costs time)
    counted = min(steps, 10)
    with LaunchCounter() as lc:
        for _ in range(counted):
            sim.step()
    per_step = {k: (v / counted if lc.available else None) for k, v in lc.counts.items()}
    n = int(len(x))
    counts = {k: int((kind == v).sum()) for k, v in (("fluid", 0), ("wall", 1), ("dummy", 2))}
    ms = wall / steps * 1e3
    cg_ms = timer.totals["cg"] / steps * 1e3
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out = {
        "case": case.name, "l0": case.l0, "method": case.method, "particles": n, "particles_by_kind": counts,
        "preconditioner": sim.pcg.preconditioner, "skin": p.skin_ratio,
        "list_builds_per_step": builds / steps,
        "steps": steps, "dt": p.dt, "ms_per_step": ms, "particle_steps_per_s": n * steps / wall,
        "cg_iterations_mean": float(np.mean(its)), "cg_iterations_max": int(np.max(its)),
        "ms_per_cg_iteration": cg_ms / max(np.mean(its), 1e-9),
        "phases_ms": {k: v / steps * 1e3 for k, v in timer.totals.items()},
        "launches_per_step": per_step["launches"], "host_accesses_per_step": per_step["accesses"],
        "peak_rss_bytes": rss, "field_bytes_per_particle": field_bytes(sim) / n,
        "unconverged": sim.unconverged,
    }
    sim.release()
    return out


def check_case(case: Case, end_time: float, out_dir: str) -> dict:
    """``case`` run from t = 0 to ``end_time`` as an ordinary run into ``out_dir`` (health
    checks, energy budget, no frames): its status, warnings and whole-run figures."""
    from .runner import run_quiet

    scene = case.scene([f"run.end_time={end_time!r}"])
    scene.render.frame_interval = 0.0
    s = run_quiet(scene, out_dir)
    e = s.get("energy") or {}
    return {"case": case.name, "l0": case.l0, "method": case.method, "end_time": end_time,
            "status": s["status"], "warnings": s.get("warnings", []), "steps": s.get("steps"),
            "wall_time_s": s.get("wall_time_s"), "particle_steps_per_s": s.get("particle_steps_per_s"),
            "max_energy_growth": e.get("max_growth"), "max_speed_ratio": e.get("max_speed_ratio"),
            "removed": s.get("removed_particles"), "out": out_dir}


def field_bytes(sim) -> int:
    """Bytes of every Taichi field the simulation owns (state, grid, list, PPE, PCG, step)."""
    total = 0
    for owner in (sim.state, sim.grid, sim.nlist, sim.ppe, sim.kernels, sim.pcg, sim.coarse):
        if owner is None:
            continue
        for f in vars(owner).values():
            if isinstance(f, (ti.ScalarField, ti.MatrixField)):
                comps = f.n * f.m if isinstance(f, ti.MatrixField) else 1
                size = np.dtype(ti.lang.util.to_numpy_type(f.dtype)).itemsize
                total += int(np.prod(f.shape or (1,))) * comps * size
    return total


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    cur = backend.current()
    threads = ti.lang.impl.current_cfg().cpu_max_num_threads if cur["device_arch"] in ("x64", "arm64") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "threads": threads, "arch": cur["arch"], "device_arch": cur["device_arch"],
            "precision": cur["precision"], "taichi": cur["taichi_version"], "python": platform.python_version()}


def _check_writable(path):
    """Refuse a --json file that cannot be written before the benchmark runs, not after."""
    import tempfile

    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise UsageError(f"--json {path}: is a folder; give a file name")
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise UsageError(f"--json {path}: cannot write there: {folder} {why}")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UsageError(f"--json {path}: cannot write in {folder}: {exc.strerror or exc}") from None
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise UsageError(f"--json {path}: the file is not writable")


def main(argv):
    p = Parser(prog="python -m taichi_mps bench", description="Benchmark table.")
    backend_args(p)
    p.add_argument("--case", action="append", default=None, metavar="NAME[:L0]",
                   help="case name, optionally with l0 (repeatable; default: the 2D cases)")
    p.add_argument("--method", action="append", choices=METHODS, default=None,
                   help="numerics.method preset (repeatable; default: default and classical)")
    p.add_argument("--steps", type=_count(1), default=100)
    p.add_argument("--warmup", type=_count(0), default=10)
    p.add_argument("--check", type=float, default=None, metavar="T",
                   help="run each case from t = 0 to T with every health check instead of timing steps")
    p.add_argument("--out", default=os.path.join("renders", "bench"), help="--check: folder of the runs")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--preconditioner", choices=PRECONDITIONERS, default=None,
                   help="CG preconditioner (default: each case's, i.e. auto)")
    p.add_argument("--threads", type=_count(1), default=None, metavar="N",
                   help="CPU threads of the Taichi runtime (default: every core)")
    p.add_argument("--skin", type=float, default=None, metavar="L0",
                   help="Verlet skin of the neighbour list in l0 (default: each case's, 0.3; 0: rebuilt every step)")
    a = p.parse_args(argv)
    if a.check is not None and not a.check > 0:
        p.error(f"--check {a.check}: expected a positive end time [s]")
    if a.json:
        _check_writable(a.json)
    cases = select(a.case, a.method or ["default", "classical"])
    threads = {"cpu_max_num_threads": a.threads} if a.threads else {}
    backend.init(arch=a.arch, precision=a.precision, **threads)
    results = []
    if a.check is not None:
        print(f"{'case':15s} {'l0':>7s} {'method':>15s} {'status':>24s} {'steps':>6s} {'p-steps/s':>10s} "
              f"{'E growth':>9s} {'speed':>6s} {'removed':>7s}")
        for c in cases:
            r = check_case(c, a.check, os.path.join(a.out, f"{c.name}_{c.l0:g}_{c.method}"))
            results.append(r)
            growth = "n/a" if r["max_energy_growth"] is None else f"{r['max_energy_growth']:+.4f}"
            speed = "n/a" if r["max_speed_ratio"] is None else f"{r['max_speed_ratio']:.2f}"
            print(f"{c.name:15s} {c.l0:7.4g} {c.method:>15s} {r['status']:>24s} {r['steps'] or 0:6d} "
                  f"{r['particle_steps_per_s'] or 0:10.0f} {growth:>9s} {speed:>6s} {r['removed'] or 0:7d}", flush=True)
            for w in r["warnings"]:
                print(f"    warning: {w}")
    else:
        head = (f"{'case':15s} {'l0':>7s} {'method':>15s} {'particles':>9s} {'F/W/D':>16s} {'ms/step':>8s} "
                f"{'p-steps/s':>10s} {'CG it':>6s} {'max':>5s} {'ms/it':>6s} {'M':>8s} {'lists':>5s}  "
                f"phases % (grid expl dens src cg pgrad)  B/particle  launch  access")
        m = machine()
        print(f"{m['cpu']}: {m['cores']} cores, {m['threads'] or 'n/a'} Taichi threads, {m['device_arch']}, "
              f"{m['precision']}")
        print(head)
        for c in cases:
            r = run_case(c, a.steps, a.warmup, a.preconditioner, a.skin)
            results.append(r)
            k = r["particles_by_kind"]
            ph = r["phases_ms"]
            tot = sum(ph.values()) or 1.0
            share = " ".join(f"{100 * ph[q] / tot:4.0f}" for q in PHASES[:-1])
            print(f"{r['case']:15s} {r['l0']:7.4g} {c.method:>15s} {r['particles']:9d} "
                  f"{k['fluid']:>6d}/{k['wall']}/{k['dummy']:<5d} {r['ms_per_step']:8.2f} "
                  f"{r['particle_steps_per_s']:10.0f} {r['cg_iterations_mean']:6.1f} {r['cg_iterations_max']:5d} "
                  f"{r['ms_per_cg_iteration']:6.3f} {r['preconditioner']:>8s} {r['list_builds_per_step']:5.2f}  "
                  f"{share}  {r['field_bytes_per_particle']:6.0f}  {_per(r['launches_per_step'])}  "
                  f"{_per(r['host_accesses_per_step'])}", flush=True)
    if a.json:
        from ..io.atomic import write_json

        write_json(a.json, {"machine": machine(), "cases": results})
    failed = [r for r in results if a.check is not None and r["status"] != "completed"]
    return 3 if failed else 0


def _per(v):
    return "   n/a" if v is None else f"{v:6.1f}"


def _count(least):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        if v < least:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {least}")
        return v
    return parse


def select(specs, methods=("default",)):
    """The cases named by ``--case`` specs (default: the 2D ones), once per method."""
    if not specs:
        sizes = [(n, l0) for n, l0 in SIZES if n == "mpsbasic_2d"]
    else:
        sizes = []
        for s in specs:
            name, _, l0 = s.partition(":")
            if name not in {n for n, _ in SIZES}:
                raise UsageError(f"--case {s}: expected one of {', '.join(sorted({n for n, _ in SIZES}))}[:L0]")
            if l0:
                try:
                    if not float(l0) > 0:
                        raise ValueError
                except ValueError:
                    raise UsageError(f"--case {s}: l0 = {l0!r} is not a positive number") from None
                sizes.append((name, float(l0)))
            else:
                sizes += [(n, v) for n, v in SIZES if n == name]
    return [Case(name, l0, m) for name, l0 in sizes for m in methods]
