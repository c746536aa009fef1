"""Running a scene: the run loop, on top of the run directory, the outputs and the
progress display.

Ctrl-C stops after the current step, flushes every output and writes a checkpoint.
"""
import os
import signal
import sys
import threading
import time as _time

from .. import backend
from ..errors import RunError
from ..io.atomic import write_json
from ..scene.build import build_particles, count_particles, estimate_bytes, solid_regions, solver_params
from ..scene.schema import Scene
from ..solver.health import HealthPolicy
from ..solver.simulation import Simulation
from ..solver.stepping import TimeStepper
from ..state import FLUID, Kind
from .outputs import Outputs, summary
from .progress import Progress
from .rundir import RunDir, resolve_resume

STATUS_EXIT = {"completed": 0, "diverged": 3, "interrupted": 130}


class Runner:
    def __init__(self, scene: Scene, out_dir: str, *, renderer=None, resume=None,
                 overwrite=False, quiet=False, frame_every=None, checkpoint_every=None,
                 end_time=None, progress_stream=None):
        self.scene = scene
        self.out = out_dir
        self.dir = RunDir(out_dir)
        self.quiet = quiet
        self.stream = progress_stream or sys.stderr
        self.end_time = end_time if end_time is not None else scene.run.end_time
        resume_file = resolve_resume(resume) if resume else None
        self.dir.prepare(overwrite, resume_file is not None)
        self.params = solver_params(scene)
        check_memory(scene, count_particles(scene), self.params)
        x, kind, v = build_particles(scene)
        self.sim = Simulation(x, kind, self.params, scene.domain.lo, scene.domain.hi, v=v,
                              solids=solid_regions(scene))
        self.policy = HealthPolicy(scene.health, adaptive=self.params.courant > 0,
                                   n_fluid0=int((kind == FLUID).sum()), dt=self.params.dt)
        self.counts = {k.name.lower(): int((kind == k).sum()) for k in Kind if k != Kind.REMOVED}
        self.outputs = Outputs(scene, self.dir, self.sim, x, kind, renderer=renderer,
                               frame_every=frame_every, checkpoint_every=checkpoint_every)
        self.warnings = []
        self.cg_max = 0
        self.wall_time_before = 0.0
        self.status = "running"
        self.reason = ""
        self.resumed_from = None
        if resume_file:
            self._restore(resume_file)

    @property
    def renderer(self):
        return self.outputs.renderer

    @renderer.setter
    def renderer(self, r):
        self.outputs.renderer = r

    def _restore(self, path):
        from ..io import checkpoint as ckpt

        data = ckpt.load(path)
        try:
            self.sim.load_state_dict(data)
        except ValueError as exc:
            raise RunError(f"--resume {path}: {exc}") from None
        self.cg_max = int(data.get("cg_max", 0))
        self.wall_time_before = float(data.get("wall_time", 0.0))
        self.outputs.restore(self.sim.time, int(data.get("frames", 0)))
        self.resumed_from = path

    def _extra(self):
        return {"cg_max": self.cg_max, "wall_time": self.wall_time_before + self._elapsed()}

    def _elapsed(self):
        return _time.perf_counter() - self._t0

    # ---- the loop ------------------------------------------------------------------------
    def execute(self) -> dict:
        sim, out = self.sim, self.outputs
        self._t0 = _time.perf_counter()
        steps0 = sim.steps
        out.start()
        stop = {"flag": False}

        def on_sigint(signum, frame):
            stop["flag"] = True

        main_thread = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
        progress = Progress(sim, self.scene.name, self.end_time, sum(self.counts.values()),
                            quiet=self.quiet, stream=self.stream)
        stepper = TimeStepper(sim, self.policy)
        try:
            out.write_due(self._extra, checkpoints=False)
            eps = 1e-9 * max(1.0, self.end_time)
            while sim.time < self.end_time - eps and not stop["flag"]:
                adv = stepper.advance(self.end_time)
                for w in adv.warnings:
                    self.warnings.append(w)
                    if not self.quiet:
                        print(f"warning: {w}", file=self.stream, flush=True)
                if adv.stopped:
                    if adv.kept:
                        out.write_due(self._extra, adv.info.dt)
                    self.status = "diverged"
                    self.reason = adv.reason
                    break
                self.cg_max = max(self.cg_max, adv.info.solve.iterations)
                out.write_due(self._extra, adv.info.dt)
                progress.update()
            if self.status != "diverged":
                self.status = "interrupted" if stop["flag"] else "completed"
            if stop["flag"]:
                self.reason = f"interrupted by the user at t = {sim.time:.6g} s (step {sim.steps})"
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
            progress.close()
        last = out.checkpoint(self._extra()) if (self.status != "completed" or out.checkpoint_every > 0) else None
        out.finish()
        summ = summary(self.scene, sim, out, status=self.status, reason=self.reason, counts=self.counts,
                       wall=self.wall_time_before + self._elapsed(),
                       rate=sum(self.counts.values()) * (sim.steps - steps0) / max(self._elapsed(), 1e-9),
                       cg_max=self.cg_max, warnings=self.warnings, resumed_from=self.resumed_from)
        summ["last_checkpoint"] = last
        write_json(self.dir.join("summary.json"), summ)
        return summ


def run_quiet(scene, out_dir):
    """Run ``scene`` into ``out_dir`` (replacing a run there) without progress output; the
    summary.  What the validation harnesses run their cases with."""
    return Runner(scene, out_dir, quiet=True, overwrite=True).execute()


def check_memory(scene, n, params):
    need = estimate_bytes(n, scene.particles.dim, params.pair_weights, backend.current()["precision"])
    avail = available_memory()
    if avail is not None and need > 0.9 * avail:
        raise RunError(f"{scene.source_path or scene.name}: {n:,} particles need about {need / 2**30:.1f} GiB "
                       f"of memory, {avail / 2**30:.1f} GiB is available; use a coarser particles.l0, "
                       f"a smaller domain, or numerics.pair_weights = false")


def available_memory():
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
