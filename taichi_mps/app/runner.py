"""Running a scene: the run loop, on top of the run directory, the outputs and the
progress display.

Ctrl-C (SIGINT), SIGTERM and SIGHUP stop after the current step, flush every output and
write a checkpoint; a run is resumed only from a checkpoint whose fingerprint matches.
"""
import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time as _time

from .. import backend, options
from ..errors import RunError
from ..io.atomic import write_json
from ..render.video import EncodeError
from ..scene.build import build, grid_shape
from ..scene.schema import Scene, scene_to_dict
from ..scene.loads import volume_line
from ..solver.health import HealthPolicy
from ..solver.memory import MemoryShort, estimate_bytes
from ..solver.simulation import Simulation
from ..solver.stepping import TimeStepper
from ..state import FLUID, Kind
from .outputs import Outputs, summary
from .progress import Progress
from .rundir import RunDir, find_resume

STATUS_EXIT = {"completed": 0, "completed_with_warnings": 0, "diverged": 3, "failed": 3, "interrupted": 130}
# signals that stop a run like Ctrl-C does (finish the step, flush, checkpoint, summary);
# the exit status is 128 + the signal's number: 130 SIGINT, 143 SIGTERM, 129 SIGHUP
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

# the sections that define a trajectory (run, render, probes and health do not)
_TRAJECTORY = ("particles", "domain", "fluid", "wall", "physics", "numerics")


def fingerprint(scene, n_particles) -> dict:
    """Everything a checkpoint's trajectory depends on, as flat ``key.path: value`` pairs."""
    from .._version import __version__

    cfg = scene_to_dict(scene)
    flat = {}

    def walk(prefix, v):
        if isinstance(v, dict):
            for k, w in v.items():
                walk(f"{prefix}.{k}" if prefix else k, w)
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for i, w in enumerate(v):
                walk(f"{prefix}[{i}]", w)
        else:
            flat[prefix] = v

    for k in _TRAJECTORY:
        walk(k, cfg[k])
    # a mesh file's content defines the geometry too, not only its name
    base = os.path.dirname(os.path.abspath(scene.source_path or "."))
    for key, items in (("wall", scene.wall), ("fluid", scene.fluid)):
        for i, item in enumerate(items):
            if item.type == "mesh" and item.file:
                flat[f"{key}[{i}].file sha256"] = _sha256(os.path.join(base, item.file))
    cur = backend.current()
    flat.update({"precision": cur["precision"], "arch": cur["arch"], "taichi_mps": __version__,
                 "particle count": int(n_particles)})
    return json.loads(json.dumps(flat))


def _sha256(path):
    import hashlib

    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return "(unreadable)"


def fingerprint_changes(old: dict, new: dict):
    """The settings that differ between two fingerprints.  A key the old one lacks and the new
    one holds at its declared default is not a change: it is a setting added since, whose
    default is what the code did before it existed (a checkpoint of an older version resumes)."""
    def added_at_default(k):
        if k in old or k not in new:
            return False
        d = options.default_at(Scene, k)
        return d is not dataclasses.MISSING and json.loads(json.dumps(d)) == new[k]

    return [f"{k}: {old.get(k, '(absent)')!r} -> {new.get(k, '(absent)')!r}"
            for k in sorted(set(old) | set(new))
            if old.get(k, "(absent)") != new.get(k, "(absent)") and not added_at_default(k)]


class Runner:
    def __init__(self, scene: Scene, out_dir: str, *, renderer=None, renderer_factory=None, resume=None,
                 resume_anyway=False, overwrite=False, quiet=False, frame_every=None, checkpoint_every=None,
                 end_time=None, progress_stream=None):
        """Every check that can fail before the first step -- settings, parameters,
        memory, particles, the renderer (``renderer_factory(capacity)``), the checkpoint
        -- runs before the output folder is touched."""
        self.scene = scene
        self.out = out_dir
        self.dir = RunDir(out_dir)
        self.quiet = quiet
        self.stream = progress_stream or sys.stderr
        self.end_time = end_time if end_time is not None else scene.run.end_time
        self.dir.check(overwrite, resume is not None)
        self.warnings = []
        if backend.current().get("fallback"):
            self._warn(backend.current()["fallback"])
        resume_file, data = find_resume(resume, self._warn) if resume else (None, None)
        self.built = build(scene, warn=self._warn, check=check_memory)
        self.params = self.built.params
        x, kind, v = self.built.x, self.built.kind, self.built.v
        self.sim = Simulation(x, kind, self.params, scene.domain.lo, scene.domain.hi, v=v, solids=self.built.regions,
                              loads=books_loads(scene), moving=self.built.moving(), sponges=self.built.sponges,
                              frame_motion=self.built.frame_motion())
        self.fingerprint = fingerprint(scene, len(x))
        if renderer is None and renderer_factory is not None:
            renderer = renderer_factory(self.sim.state.capacity)
        self.resumed_from = None
        self.resume_changes = []
        if data is not None:
            self._load(resume_file, data, resume_anyway)
        self.policy = None  # made with the outputs (its speed scale is the energy budget's)
        self.counts = {k.name.lower(): int((kind == k).sum()) for k in Kind if k != Kind.REMOVED}
        self.cg_max = int(data.get("cg_max", 0)) if data is not None else 0
        self.wall_time_before = float(data.get("wall_time", 0.0)) if data is not None else 0.0
        self.status = "running"
        self.reason = ""
        self._state_failed = False   # stopped on a state judged bad (kept for the outputs only)
        self.signal = None
        self.dir.prepare(overwrite, resume_file is not None)
        try:
            self.outputs = Outputs(self.built, self.dir, self.sim, renderer=renderer, frame_every=frame_every,
                                   checkpoint_every=checkpoint_every)
            self.policy = HealthPolicy(scene.health, adaptive=self.params.courant > 0,
                                       n_fluid0=int((kind == FLUID).sum()), dt=self.params.dt,
                                       speed_scale=self.outputs.budget.speed_scale,
                                       energy_scale=self.outputs.budget.scale,
                                       energy_scale_name=self.outputs.budget.scale_name)
            if not quiet:
                for entry in self.outputs.volumes:
                    print(volume_line(entry, scene.particles.dim), file=self.stream, flush=True)
            if not any(self.params.gravity):
                self._warn("physics.gravity is zero: the energy-growth and speed checks ([health] energy, speed) "
                           "are off, since both scale with gravity (the releasable energy, sqrt(2 g H))")
            if data is not None:
                pending = str(data.get("pending", "") or "")
                self.outputs.restore(self.sim.time, int(data.get("frames", 0)), [w for w in pending.split(",") if w])
                self.outputs.last_checkpoint = resume_file
        except BaseException:
            self.dir.rollback()
            raise

    def _warn(self, message):
        self.warnings.append(message)
        if not self.quiet:
            print(f"warning: {message}", file=self.stream, flush=True)

    def _load(self, path, data, anyway):
        stored = data.get("fingerprint")
        old = json.loads(stored) if isinstance(stored, str) else {}
        changes = fingerprint_changes(old, self.fingerprint) if old else ["(the checkpoint has no fingerprint: "
                                                                          "written by an older version)"]
        if changes and not anyway:
            listed = "; ".join(changes[:12]) + (f"; and {len(changes) - 12} more" if len(changes) > 12 else "")
            raise RunError(f"--resume {path}: the checkpoint was written with other settings ({listed}); "
                           f"resume with the same scene and options, or pass --resume-anyway to continue "
                           f"with the new ones on purpose")
        try:
            self.sim.load_state_dict(data)
        except ValueError as exc:
            raise RunError(f"--resume {path}: {exc}") from None
        if changes:
            self.resume_changes = changes
            self._warn(f"resuming {path} with changed settings: {'; '.join(changes)}")
        self.resumed_from = path

    @property
    def renderer(self):
        return self.outputs.renderer

    @renderer.setter
    def renderer(self, r):
        self.outputs.renderer = r

    def _extra(self):
        return {"cg_max": self.cg_max, "wall_time": self.wall_time_before + self._elapsed(),
                "fingerprint": json.dumps(self.fingerprint, sort_keys=True)}

    def _elapsed(self):
        return _time.perf_counter() - self._t0

    # ---- the loop ------------------------------------------------------------------------
    def execute(self) -> dict:
        sim, out = self.sim, self.outputs
        self._t0 = _time.perf_counter()
        steps0 = sim.steps
        out.start()
        stop = {"signal": None}

        def on_signal(signum, frame):
            # a second signal during the final flush lands here too: the flush goes on
            stop["signal"] = stop["signal"] or signum

        main_thread = threading.current_thread() is threading.main_thread()
        old = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS} if main_thread else {}
        progress = Progress(sim, self.scene.name, self.end_time, sum(self.counts.values()),
                            quiet=self.quiet, stream=self.stream)
        stepper = TimeStepper(sim, self.policy)
        try:
            try:
                out.write_due(self._extra, checkpoints=False)
                # a run killed outright (SIGKILL) still leaves a summary saying what it was
                write_json(self.dir.join("summary.json"), self._summary(steps0))
            except BaseException:
                self.dir.rollback()
                raise
            eps = 1e-9 * max(1.0, self.end_time)
            try:
                while sim.time < self.end_time - eps and stop["signal"] is None:
                    adv = stepper.advance(self.end_time)
                    for w in adv.warnings:
                        self._warn(w)
                    if adv.stopped:
                        if adv.kept:
                            # the outputs show the failed state; no checkpoint holds it
                            out.write_due(self._extra, adv.info.dt, checkpoints=False)
                            self._state_failed = True
                        self.status = "diverged"
                        self.reason = adv.reason
                        break
                    self.cg_max = max(self.cg_max, adv.info.solve.iterations)
                    out.write_due(self._extra, adv.info.dt)
                    progress.update()
            except MemoryShort as exc:
                # refused in the middle of a step: no checkpoint holds this state, the last
                # good one is the newest before it
                self._state_failed = True
                self.status = "failed"
                self.reason = (f"{exc} (step {sim.steps}, t = {sim.time:.6g} s); --resume from the last checkpoint "
                               f"continues on a machine with more memory")
            except OSError as exc:
                self.status = "failed"
                self.reason = (f"cannot write the outputs in {self.out} at step {sim.steps} (t = {sim.time:.6g} s): "
                               f"{exc.strerror or exc}; free space or fix the folder, then --resume from the "
                               f"last checkpoint")
            if self.status == "running":
                self.status = "interrupted" if stop["signal"] is not None else "completed"
            if self.status == "completed" and self.warnings:
                self.status = "completed_with_warnings"
            if stop["signal"] is not None:
                self.signal = signal.Signals(stop["signal"]).name
                self.reason = f"stopped by {self.signal} at t = {sim.time:.6g} s (step {sim.steps})"
            progress.close()
            return self._finish(steps0)
        finally:
            progress.close()
            for s, h in old.items():
                signal.signal(s, h)

    def _summary(self, steps0):
        sim = self.sim
        return summary(self.scene, sim, self.outputs, status=self.status, reason=self.reason, counts=self.counts,
                       wall=self.wall_time_before + self._elapsed(),
                       rate=sum(self.counts.values()) * (sim.steps - steps0) / max(self._elapsed(), 1e-9),
                       cg_max=self.cg_max, warnings=self.warnings, resumed_from=self.resumed_from)

    def _finish(self, steps0):
        out = self.outputs
        last = None
        try:
            if self._state_failed:
                # the last good checkpoint is the newest from before the failure was detected
                last = out.last_checkpoint
            elif self.status not in ("completed", "completed_with_warnings") or out.checkpoint_every > 0:
                last = out.checkpoint(self._extra())
            try:
                out.finish()
            except EncodeError as exc:
                # the frames are kept: `render` makes the video again once the encoder works
                self.warnings.append(f"{exc}; the frames are in {out.dir.join('frames')}, "
                                     f"'python -m taichi_mps render {self.out}' encodes them again")
                if self.status == "completed":
                    self.status = "completed_with_warnings"
        except OSError as exc:
            self.status = "failed"
            self.reason = (self.reason + "; " if self.reason else "") + \
                f"the final outputs could not be written: {exc.strerror or exc}"
        summ = self._summary(steps0)
        summ["last_checkpoint"] = last
        summ["signal"] = self.signal
        summ["resumed_with_changes"] = self.resume_changes
        summ["exit_status"] = exit_status(summ)
        try:
            write_json(self.dir.join("summary.json"), summ)
            # the new run has ended with its summary (and a checkpoint wherever it stopped
            # short): only now does the run it replaced go
            self.dir.commit()
        except OSError as exc:
            summ["status"] = "failed"
            summ["reason"] = (summ["reason"] + "; " if summ["reason"] else "") + \
                f"summary.json could not be written: {exc.strerror or exc}"
            summ["exit_status"] = exit_status(summ)
        return summ


def exit_status(summ) -> int:
    """0 completed, 3 diverged or failed, 128 + the signal's number when stopped by one."""
    if summ["status"] == "interrupted" and summ.get("signal"):
        return 128 + int(getattr(signal, summ["signal"]))
    return STATUS_EXIT.get(summ["status"], 1)


def run_quiet(scene, out_dir):
    """Run ``scene`` into ``out_dir`` (replacing a run there) without progress output; the
    summary.  What the validation harnesses run their cases with."""
    return Runner(scene, out_dir, quiet=True, overwrite=True).execute()


def books_loads(scene) -> bool:
    """A run books the loads of its solids when one is named (forces.csv)."""
    return any(w.name for w in scene.wall)


def check_memory(scene, n, params):
    """Refuse a scene whose particles, neighbour list, grid and preconditioner will not fit
    in memory (:func:`taichi_mps.solver.memory.estimate_bytes`)."""
    shape = grid_shape(scene, params)
    cells = math.prod(shape)
    cur = backend.current()
    pre = params.resolved_preconditioner(cur["device_arch"], n)
    need = estimate_bytes(n, scene.particles.dim, params, cur["precision"], shape, pre, books_loads(scene))
    avail = backend.available_memory()
    if avail is not None and need > 0.9 * avail:
        raise RunError(f"{scene.source_path or scene.name}: {n:,} particles and a neighbour grid of {cells:,} "
                       f"cells need about {need / 2**30:.1f} GiB of memory, {avail / 2**30:.1f} GiB is "
                       f"available; use a coarser particles.l0, a smaller [domain], or "
                       f"numerics.pair_weights = false")
