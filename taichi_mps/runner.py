"""Running a scene: the simulation loop with its outputs.

Output folder (``renders/<scene>/`` by default)::

    probes.csv        one row per output interval (t, step, dt, cg_iterations, cg_residual,
                      n_fluid, n_removed, then one column per probe)
    summary.json      configuration, backend, counts, timings, solver statistics, status
    particles/        ParaView snapshots: particles_NNNNN.vtp + particles.pvd
    checkpoints/      checkpoint_SSSSSSSSS.npz every checkpoint interval and at any stop
    frames/, video.mp4   from the renderer (see taichi_mps.render), unless disabled

Every file is written atomically.  Ctrl-C stops after the current step, flushes every
output and writes a checkpoint.
"""
import math
import os
import platform
import shutil
import signal
import sys
import time as _time

import numpy as np

from . import backend
from .config import Scene, scene_to_dict
from .io import checkpoint as ckpt
from .io import probes_csv
from .io.atomic import write_json
from .io.vtk import write_pvd, write_vtp
from .probes import make_probes
from .health import HealthPolicy, likely_fix
from .scene import build_particles, count_particles, estimate_bytes, solid_regions, solver_params
from .simulation import Simulation
from .state import FLUID, Kind

STATUS_EXIT = {"completed": 0, "diverged": 3, "interrupted": 130}


class RunError(Exception):
    """A run that cannot start (existing output, bad resume file); exit status 2."""


class _Schedule:
    """Event times k*interval; ``due(t)`` is true once per event at the first t reaching it."""

    def __init__(self, interval, start_time=0.0, include_start=True):
        self.interval = interval
        if interval <= 0:
            self.next = math.inf
            return
        k = math.ceil(start_time / interval - 1e-6)
        if not include_start and abs(k * interval - start_time) < 1e-6 * interval:
            k += 1
        self.k = k
        self.next = k * interval

    def due(self, t, dt_hint=0.0):
        if t >= self.next - 1e-6 * max(self.interval, dt_hint):
            self.k = math.floor(t / self.interval + 1e-6) + 1
            self.next = self.k * self.interval
            return True
        return False


class Runner:
    def __init__(self, scene: Scene, out_dir: str, *, renderer=None, resume=None,
                 overwrite=False, quiet=False, frame_every=None, checkpoint_every=None,
                 end_time=None, progress_stream=None):
        self.scene = scene
        self.out = out_dir
        self.renderer = renderer
        self.quiet = quiet
        self.stream = progress_stream or sys.stderr
        self.end_time = end_time if end_time is not None else scene.run.end_time
        self.frame_every = scene.render.frame_interval if frame_every is None else frame_every
        self.checkpoint_every = scene.run.checkpoint_interval if checkpoint_every is None else checkpoint_every
        resume_file = self._resolve_resume(resume) if resume else None
        self._prepare_dir(overwrite, resume_file is not None)
        self.params = solver_params(scene)
        _check_memory(scene, count_particles(scene), self.params)
        x, kind, v = build_particles(scene)
        self.sim = Simulation(x, kind, self.params, scene.domain.lo, scene.domain.hi, v=v,
                              solids=solid_regions(scene))
        self.policy = HealthPolicy(scene.health, adaptive=self.params.courant > 0,
                                   n_fluid0=int((kind == FLUID).sum()))
        self.warnings = []
        self.counts = {k.name.lower(): int((kind == k).sum()) for k in Kind if k != Kind.REMOVED}
        self.probes = make_probes(scene, x, kind)
        self.table = probes_csv.ProbeTable(os.path.join(self.out, "probes.csv"), [p.name for p in self.probes])
        self.snapshots = []
        self.frames = 0
        self.cg_max = 0
        self.wall_time_before = 0.0
        self.status = "running"
        self.reason = ""
        if resume_file:
            self._restore(resume_file)

    # ---- setup ---------------------------------------------------------------------------
    def _resolve_resume(self, resume):
        path = resume
        if os.path.isdir(resume):
            path = ckpt.latest(os.path.join(resume, "checkpoints"))
            if path is None:
                raise RunError(f"--resume {resume}: no checkpoints/checkpoint_*.npz in that folder")
        if not os.path.isfile(path):
            raise RunError(f"--resume {resume}: no such checkpoint file")
        return path

    _OUTPUTS = ("probes.csv", "summary.json", "video.mp4", "video.gif")
    _FOLDERS = ("frames", "particles", "checkpoints", "plots")

    def _prepare_dir(self, overwrite, resuming):
        """Refuse to mix two runs in one folder; --overwrite clears the old one first."""
        existing = [f for f in self._OUTPUTS + self._FOLDERS if os.path.exists(os.path.join(self.out, f))]
        if existing and not resuming:
            if not overwrite:
                raise RunError(f"{self.out} already holds a run ({', '.join(existing)}); pass "
                               f"--overwrite to replace it, --out to write elsewhere, or --resume")
            for f in existing:
                path = os.path.join(self.out, f)
                shutil.rmtree(path) if os.path.isdir(path) else os.unlink(path)
        os.makedirs(self.out, exist_ok=True)

    def _restore(self, path):
        data = ckpt.load(path)
        st = self.sim.state
        if data["x"].shape != (st.capacity, st.dim):
            raise RunError(f"--resume {path}: checkpoint holds {data['x'].shape[0]} particles in "
                           f"{data['x'].shape[1]}D, this scene has {st.capacity} in {st.dim}D")
        real = backend.np_real()
        st.x.from_numpy(data["x"].astype(real))
        st.v.from_numpy(data["v"].astype(real))
        st.p.from_numpy(data["p"].astype(real))
        st.kind.from_numpy(data["kind"].astype(np.int32))
        self.sim.time = data["time"]
        self.sim.steps = data["steps"]
        self.sim.removed = int(data.get("extra_removed", 0))
        self.sim.cg_iterations_total = int(data.get("extra_cg_total", 0))
        self.sim.unconverged = int(data.get("extra_unconverged", 0))
        self.cg_max = int(data.get("extra_cg_max", 0))
        self.wall_time_before = float(data.get("extra_wall_time", 0.0))
        self.frames = int(data.get("extra_frames", 0))
        old_csv = os.path.join(self.out, "probes.csv")
        if os.path.exists(old_csv):
            rows = probes_csv.read(old_csv)
            keep = [i for i, t in enumerate(rows["t"]) if t <= self.sim.time + 1e-12]
            self.table.extend_from([[rows[c][i] if c in rows else float("nan") for c in self.table.columns]
                                    for i in keep])
        pvd = os.path.join(self.out, "particles", "particles.pvd")
        if os.path.exists(pvd):
            from .io.vtk import read_pvd

            self.snapshots = [(t, os.path.relpath(f, os.path.dirname(pvd)))
                              for t, f in read_pvd(pvd) if t <= self.sim.time + 1e-12]
        self.resumed_from = path

    # ---- outputs -------------------------------------------------------------------------
    def _row(self, snap):
        info = self.sim.last
        fluid = int((snap["kind"] == FLUID).sum())
        row = {"t": self.sim.time, "step": self.sim.steps, "dt": info.dt if info else 0.0,
               "cg_iterations": info.solve.iterations if info else 0,
               "cg_residual": info.solve.residual if info else 0.0,
               "n_fluid": fluid, "n_removed": self.sim.removed}
        for p in self.probes:
            row[p.name] = p(snap)
        self.table.add(row)

    def _snapshot(self, snap):
        folder = os.path.join(self.out, "particles")
        name = f"particles_{len(self.snapshots):05d}.vtp"
        present = snap["kind"] != Kind.REMOVED
        write_vtp(os.path.join(folder, name), snap["x"][present], {
            "velocity": snap["v"][present], "pressure": snap["p"][present],
            "number_density": snap["n"][present], "kind": snap["kind"][present].astype(np.int32)})
        self.snapshots.append((self.sim.time, name))
        write_pvd(os.path.join(folder, "particles.pvd"), self.snapshots)

    def _checkpoint(self, snap):
        path = os.path.join(self.out, "checkpoints", f"checkpoint_{self.sim.steps:09d}.npz")
        ckpt.save(path, snap, self.sim.time, self.sim.steps, {
            "removed": self.sim.removed, "cg_total": self.sim.cg_iterations_total,
            "unconverged": self.sim.unconverged, "cg_max": self.cg_max,
            "wall_time": self.wall_time_before + self._elapsed(), "frames": self.frames})
        # a run resumed from here builds its neighbour list at these positions: so does this one
        self.sim.invalidate_neighbours()
        return path

    def _frame(self, snap):
        if self.renderer is None:
            return
        self.renderer.frame(snap, self.sim.time, self.frames)
        self.frames += 1

    def _elapsed(self):
        return _time.perf_counter() - self._t0

    def summary(self):
        sim = self.sim
        wall = self.wall_time_before + self._elapsed()
        steps_here = sim.steps - self._steps0
        present = sum(self.counts.values())
        cur = backend.current()
        return {
            "scene": self.scene.name,
            "scene_file": self.scene.source_path,
            "status": self.status,
            "reason": self.reason,
            "arch": cur["arch"], "device_arch": cur["device_arch"], "precision": cur["precision"],
            "taichi_version": cur["taichi_version"],
            "python": platform.python_version(), "machine": platform.machine(),
            "particles": dict(self.counts, total=present),
            "steps": sim.steps,
            "simulated_time": sim.time,
            "wall_time_s": wall,
            "particle_steps_per_s": present * steps_here / max(self._elapsed(), 1e-9),
            "cg_iterations": {"mean": sim.cg_iterations_total / max(sim.steps, 1), "max": self.cg_max},
            # what numerics.preconditioner = "auto" resolved to for this run
            "preconditioner": sim.pcg.preconditioner,
            "neighbour_list_builds": sim.list_builds,
            "unconverged_solves": sim.unconverged,
            "removed_particles": sim.removed,
            "frames": self.frames,
            "warnings": self.warnings,
            "probes": {p.name: p.describe() for p in self.probes},
            "config": scene_to_dict(self.scene),
            "resumed_from": getattr(self, "resumed_from", None),
        }

    # ---- the loop ------------------------------------------------------------------------
    def execute(self) -> dict:
        sim = self.sim
        self._t0 = _time.perf_counter()
        self._steps0 = sim.steps
        start = sim.time
        fresh = start == 0.0 and sim.steps == 0
        out_s = _Schedule(self.scene.run.output_interval, start, include_start=fresh)
        snap_s = _Schedule(self.scene.run.snapshot_interval, start, include_start=fresh)
        frame_s = _Schedule(self.frame_every if self.renderer else 0.0, start, include_start=fresh)
        ckpt_s = _Schedule(self.checkpoint_every, start, include_start=False)
        stop = {"flag": False}

        def on_sigint(signum, frame):
            stop["flag"] = True

        old = signal.signal(signal.SIGINT, on_sigint) if _main_thread() else None
        progress = _Progress(self, quiet=self.quiet, stream=self.stream)
        try:
            self._outputs(out_s, snap_s, frame_s, None)
            eps = 1e-9 * max(1.0, self.end_time)
            retry_dt = None
            dt_cap = math.inf  # after a retry, dt grows back to the chosen one by 1.2x a step
            grow = False
            while sim.time < self.end_time - eps and not stop["flag"]:
                if retry_dt is not None:
                    dt = retry_dt
                else:
                    chosen = sim.choose_dt()  # one max-speed reduction a step
                    if grow:
                        dt_cap = dt_cap * 1.2 if dt_cap * 1.2 < chosen else math.inf
                    dt = min(chosen, dt_cap)
                floor = self.scene.health.min_dt_ratio * self.params.dt
                if self.params.courant > 0 and dt < floor:
                    # a collapsing adaptive step keeps the Courant number in bounds while the
                    # velocities run away: the flow has blown up
                    vmax = sim.kernels.max_speed()
                    self.status = "diverged"
                    self.reason = (f"the adaptive time step collapsed to {dt:.3g} s (below "
                                   f"{self.scene.health.min_dt_ratio:g} x numerics.dt) with velocities "
                                   f"up to {vmax:.3g} m/s at step {sim.steps} (t = {sim.time:.6g} s): the "
                                   f"flow has blown up; likely fix: reduce numerics.dt or numerics.courant")
                    break
                dt = min(dt, self.end_time - sim.time)
                info = sim.step(dt)
                verdict = self.policy.judge(info, info.health, sim.removed, dt)
                for w in verdict.warnings:
                    self.warnings.append(f"step {sim.steps}, t = {sim.time:.6g} s: {w}")
                    if not self.quiet:
                        print(f"warning: {self.warnings[-1]}", file=self.stream, flush=True)
                if verdict.action == "retry":
                    sim.undo()
                    retry_dt = verdict.dt
                    continue
                if retry_dt is not None:
                    dt_cap = retry_dt
                grow = retry_dt is None and dt_cap < math.inf
                retry_dt = None
                if verdict.action == "stop":
                    bad_step, bad_t = sim.steps, sim.time
                    if verdict.undo:
                        sim.undo()  # keep the last good state
                    else:
                        self._outputs(out_s, snap_s, frame_s, ckpt_s, dt)
                    self.status = "diverged"
                    self.reason = (f"{verdict.reason} at step {bad_step} (t = {bad_t:.6g} s); "
                                   f"likely fix: {likely_fix(verdict.reason)}")
                    break
                self.cg_max = max(self.cg_max, info.solve.iterations)
                self._outputs(out_s, snap_s, frame_s, ckpt_s, dt)
                progress.update()
            if self.status != "diverged":
                self.status = "interrupted" if stop["flag"] else "completed"
            if stop["flag"]:
                self.reason = f"interrupted by the user at t = {sim.time:.6g} s (step {sim.steps})"
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
            progress.close()
        snap = sim.to_numpy()
        last = self._checkpoint(snap) if (self.status != "completed" or self.checkpoint_every > 0) else None
        self.table.flush()
        if self.renderer is not None:
            self.renderer.finish()
        summary = self.summary()
        summary["last_checkpoint"] = last
        write_json(os.path.join(self.out, "summary.json"), summary)
        return summary

    def _outputs(self, out_s, snap_s, frame_s, ckpt_s, dt=0.0):
        t = self.sim.time
        want = [out_s.due(t, dt), snap_s.due(t, dt), frame_s.due(t, dt), ckpt_s.due(t, dt) if ckpt_s else False]
        if not any(want):
            return
        snap = self.sim.to_numpy()
        if want[0]:
            self._row(snap)
            self.table.flush()
        if want[1]:
            self._snapshot(snap)
        if want[2]:
            self._frame(snap)
        if want[3]:
            self._checkpoint(snap)


def _check_memory(scene, n, params):
    need = estimate_bytes(n, scene.particles.dim, params.pair_weights, backend.current()["precision"])
    avail = _available_memory()
    if avail is not None and need > 0.9 * avail:
        raise RunError(f"{scene.source_path or scene.name}: {n:,} particles need about {need / 2**30:.1f} GiB "
                       f"of memory, {avail / 2**30:.1f} GiB is available; use a coarser particles.l0, "
                       f"a smaller domain, or numerics.pair_weights = false")


def _available_memory():
    if backend.current()["device_arch"] == "cuda":
        return None  # device memory: Taichi's own allocator reports the failure
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return None


def _main_thread():
    import threading

    return threading.current_thread() is threading.main_thread()


class _Progress:
    """A rich progress bar on a terminal; a plain line every 5% otherwise; nothing if quiet."""

    def __init__(self, runner, quiet, stream):
        self.r = runner
        self.quiet = quiet
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.t0 = _time.perf_counter()
        self.steps0 = runner.sim.steps
        self.next_line = 0.0
        self.bar = None
        if not quiet and self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                TextColumn("t={task.completed:.4g}/{task.total:.4g} s"),
                                TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                                console=Console(file=stream), transient=False)
            self.task = self.bar.add_task(runner.scene.name, total=runner.end_time, info="")
            self.bar.start()

    def _info(self):
        sim = self.r.sim
        el = max(_time.perf_counter() - self.t0, 1e-9)
        rate = sum(self.r.counts.values()) * (sim.steps - self.steps0) / el
        it = sim.last.solve.iterations if sim.last else 0
        dt = sim.last.dt if sim.last else 0.0
        return f"step {sim.steps} dt={dt:.3g} cg={it} removed={sim.removed} {rate / 1e3:.0f}k p-steps/s"

    def update(self):
        if self.quiet:
            return
        t = self.r.sim.time
        if self.bar is not None:
            self.bar.update(self.task, completed=t, info=self._info())
        elif t >= self.next_line - 1e-12:
            self.next_line = t + 0.05 * self.r.end_time
            el = _time.perf_counter() - self.t0
            print(f"[{self.r.scene.name}] t={t:.4g}/{self.r.end_time:.4g} s {self._info()} "
                  f"wall {el:.1f}s", file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.stop()
