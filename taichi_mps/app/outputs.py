"""The outputs of a run: their schedules, the writers and the summary.

Every file is written atomically (:mod:`taichi_mps.io.atomic`).  Probes read numpy
snapshots; nothing here reaches into the solver beyond its accessors (``to_numpy``,
``state_dict``, ``last`` and the counters).
"""
import math
import os
import platform

import numpy as np

from .. import backend
from ..io import checkpoint as ckpt
from ..io import forces_csv, probes_csv
from ..io.vtk import read_pvd, write_pvd, write_vtp
from ..scene.energy import EnergyBudget
from ..scene.loads import MomentumBalance, SolidLoads, displaced_volumes
from ..scene.probes import make_probes
from ..scene.schema import scene_to_dict
from ..state import FLUID, Kind


class Schedule:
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


class Outputs:
    """probes.csv, ParaView snapshots, frames and checkpoints of one run in ``rundir``."""

    def __init__(self, built, rundir, sim, renderer=None, frame_every=None, checkpoint_every=None):
        """``built``: the :class:`~taichi_mps.scene.build.BuiltScene` the simulation was made
        from."""
        scene = built.scene
        self.scene = scene
        self.dir = rundir
        self.sim = sim
        self.renderer = renderer
        self.frame_every = scene.render.frame_interval if frame_every is None else frame_every
        self.checkpoint_every = scene.run.checkpoint_interval if checkpoint_every is None else checkpoint_every
        self.probes = make_probes(scene, built.x, built.kind, built.motions)
        self.budget = EnergyBudget(scene, built.x, built.kind, built.v, built.obstacles)
        self.energy = {"E0": self.budget.e0, "released": self.budget.released, "scale": self.budget.scale,
                       "scale_is": self.budget.scale_name,
                       "speed_scale": self.budget.speed_scale, "max_growth": None, "t_max_growth": None,
                       "max_change": None, "max_speed_ratio": None, "t_max_speed_ratio": None}
        self.table = probes_csv.ProbeTable(rundir.join("probes.csv"), [p.name for p in self.probes])
        self.loads = SolidLoads(scene, built.owner, built.motions)
        self.forces = (forces_csv.ForceTable(rundir.join("forces.csv"), self.loads.columns())
                       if self.loads else None)
        self.force_stats = {}
        # the fluid's momentum against gravity and every solid's impulse (runs that book loads)
        # (not in a moving frame: its inertial forces' impulse is no solid's, the balance would not close)
        self.balance = (MomentumBalance(scene, built.x, built.kind, built.v)
                        if self.loads and built.frame_motion() is None else None)
        self.volumes = displaced_volumes(scene, built.volumes)
        self.momentum = None
        self.last_checkpoint = None   # the newest checkpoint written (or resumed from)
        self.snapshots = []
        self.frames = 0
        # the outputs due at the current step that are not (yet) written: a write that failed
        # (a full disk) is recorded in the final checkpoint and written first on resume
        self.pending = []
        self._redo = set()

    # ---- resume --------------------------------------------------------------------------
    def restore(self, time, frames, pending=()):
        """Keep the rows and snapshots of the run being resumed up to ``time``; ``pending``:
        the outputs due at ``time`` that the run could not write (its checkpoint's list),
        written again at the first :meth:`write_due` unless the files on disk hold them."""
        self.frames = frames
        old_csv = self.dir.join("probes.csv")
        if os.path.exists(old_csv):
            rows = probes_csv.read(old_csv)
            keep = [i for i, t in enumerate(rows["t"]) if t <= time + 1e-12]
            self.table.extend_from([[rows[c][i] if c in rows else float("nan") for c in self.table.columns]
                                    for i in keep])
            for i in keep:  # the budget's extremes over the rows kept
                if "energy_growth" in rows:
                    self._track({"growth": rows["energy_growth"][i], "change": rows["E_change"][i],
                                 "speed_ratio": rows["speed_ratio"][i]}, rows["t"][i])
        old_forces = self.dir.join("forces.csv")
        if self.forces is not None and os.path.exists(old_forces):
            _, rows = forces_csv.read_rows(old_forces)
            self.forces.keep_until(rows, time)
            for r in self.forces.rows:
                self._track_load(r[1], r[0], r[2:])
        pvd = self.dir.join("particles", "particles.pvd")
        if os.path.exists(pvd):
            self.snapshots = [(t, os.path.relpath(f, os.path.dirname(pvd)))
                              for t, f in read_pvd(pvd) if t <= time + 1e-12]
        at = lambda ts: bool(ts) and abs(ts[-1] - time) <= 1e-12 * max(1.0, abs(time))
        held = {"row": at(self.table.times()), "snapshot": at([t for t, _ in self.snapshots])}
        self._redo = {w for w in pending if w in ("row", "snapshot", "frame") and not held.get(w, False)}

    # ---- schedules -----------------------------------------------------------------------
    def start(self):
        """Schedules from the simulation's current time (t = 0 included on a fresh run)."""
        sim = self.sim
        start = sim.time
        fresh = start == 0.0 and sim.steps == 0
        self.out_s = Schedule(self.scene.run.output_interval, start, include_start=fresh)
        self.snap_s = Schedule(self.scene.run.snapshot_interval, start, include_start=fresh)
        self.frame_s = Schedule(self.frame_every if self.renderer else 0.0, start, include_start=fresh)
        self.ckpt_s = Schedule(self.checkpoint_every, start, include_start=False)

    def write_due(self, extra, dt=0.0, checkpoints=True):
        """Write whatever is due at the simulation's time; ``extra()`` gives the run's own
        counters for a checkpoint.  ``checkpoints``: False, or a callable asked after the row
        is written (and judged) whether a due checkpoint may hold this state."""
        t = self.sim.time
        redo, self._redo = self._redo, set()
        want = [self.out_s.due(t, dt) or "row" in redo, self.snap_s.due(t, dt) or "snapshot" in redo,
                (self.frame_s.due(t, dt) or "frame" in redo) and self.renderer is not None,
                self.ckpt_s.due(t, dt) if checkpoints else False]
        self.pending = [w for w, on in zip(("row", "snapshot", "frame"), want) if on]
        if not any(want):
            return
        snap = self.sim.to_numpy()
        if want[0]:
            self._row(snap)
            self.table.flush()
            self.pending.remove("row")
        if want[1]:
            self._snapshot(snap)
            self.pending.remove("snapshot")
        if want[2]:
            self._frame(snap)
            self.pending.remove("frame")
        if want[3] and (not callable(checkpoints) or checkpoints()):
            self.checkpoint(extra())

    # ---- writers -------------------------------------------------------------------------
    def _row(self, snap):
        sim = self.sim
        info = sim.last
        row = {"t": sim.time, "step": sim.steps, "dt": info.dt if info else 0.0,
               "cg_iterations": info.solve.iterations if info else 0,
               "cg_residual": info.solve.residual if info else 0.0,
               "n_fluid": int((snap["kind"] == FLUID).sum()), "n_removed": sim.removed}
        diag = self.budget.measure(snap, sim.work_done())
        row.update({"E_kinetic": diag["kinetic"], "E_potential": diag["potential"], "E_removed": diag["removed"],
                    "W_solids": diag["work"],
                    "E_change": diag["change"],
                    "energy_growth": diag["growth"], "speed_ratio": diag["speed_ratio"],
                    "close_fraction": diag["close_fraction"], "surface_fraction": diag["surface_fraction"],
                    "spray_fraction": diag["spray_fraction"]})
        for p in self.probes:
            row[p.name] = p(snap, sim.time)
        self.table.add(row)
        self._track(diag, sim.time)
        if self.forces is not None:
            impulse, span = sim.take_impulse()
            if span > 0.0:  # the loads of the interval that ends here (none at the start)
                for load in self.loads.measure(snap["x"], impulse / span, sim.time):
                    values = list(load.force) + list(load.moment)
                    self.forces.add(sim.time, load.name, values)
                    self._track_load(load.name, sim.time, values)
                self.forces.flush()
                if self.balance is not None:
                    self._track_momentum(self.balance.measure(snap, sim.time, sim.impulse_total), sim.time)

    def _track(self, diag, t):
        e = self.energy
        if diag["growth"] == diag["growth"] and (e["max_growth"] is None or diag["growth"] > e["max_growth"]):
            e["max_growth"], e["t_max_growth"] = diag["growth"], t
        if e["max_change"] is None or diag["change"] > e["max_change"]:
            e["max_change"] = diag["change"]
        if diag["speed_ratio"] == diag["speed_ratio"] and (
                e["max_speed_ratio"] is None or diag["speed_ratio"] > e["max_speed_ratio"]):
            e["max_speed_ratio"], e["t_max_speed_ratio"] = diag["speed_ratio"], t

    def _track_load(self, name, t, values):
        st = self.force_stats.setdefault(name, {"peak": {}, "t_peak": {}})
        cols = self.loads.columns()
        st["final"] = dict(zip(cols, (float(v) for v in values)))
        st["t_final"] = float(t)
        for c, v in zip(cols, values):
            if v == v and (c not in st["peak"] or abs(v) > abs(st["peak"][c])):
                st["peak"][c], st["t_peak"][c] = float(v), float(t)

    def _track_momentum(self, bal, t):
        worst = self.momentum["max_fraction"] if self.momentum else None
        self.momentum = dict(bal, t=t, max_fraction=worst, t_max_fraction=(self.momentum or {}).get("t_max_fraction"))
        if bal["fraction"] == bal["fraction"] and (worst is None or bal["fraction"] > worst):
            self.momentum["max_fraction"], self.momentum["t_max_fraction"] = bal["fraction"], t

    def forces_summary(self):
        """summary.json's ``forces``: per named solid its moment point, the last row and the
        largest |value| of each column with its time."""
        out = {}
        for name, _, centre, motion in self.loads.solids:
            out[name] = dict(self.force_stats.get(name, {}), moment_about=centre.tolist())
            if motion is not None:   # its own frame's row, the moment about the same point
                out[name + "@body"] = dict(self.force_stats.get(name + "@body", {}), moment_about=centre.tolist())
        return out

    def _snapshot(self, snap):
        folder = self.dir.join("particles")
        name = f"particles_{len(self.snapshots):05d}.vtp"
        present = snap["kind"] != Kind.REMOVED
        write_vtp(os.path.join(folder, name), snap["x"][present], {
            "velocity": snap["v"][present], "pressure": snap["p"][present],
            "number_density": snap["n"][present], "kind": snap["kind"][present].astype(np.int32)})
        self.snapshots.append((self.sim.time, name))
        write_pvd(os.path.join(folder, "particles.pvd"), self.snapshots)

    def _frame(self, snap):
        if self.renderer is None:
            return
        self.renderer.frame(snap, self.sim.time, self.frames)
        self.frames += 1

    def checkpoint(self, extra) -> str:
        sim = self.sim
        path = self.dir.join("checkpoints", f"checkpoint_{sim.steps:09d}.npz")
        ckpt.save(path, sim.state_dict(), dict(extra, frames=self.frames, pending=",".join(self.pending)))
        # a run resumed from here builds its neighbour list at these positions: so does this one
        sim.invalidate_neighbours()
        self.last_checkpoint = path
        return path

    def finish(self):
        self.table.flush()
        if self.renderer is not None:
            self.renderer.finish()


def summary(scene, sim, outputs, *, status, reason, counts, wall, rate, cg_max, warnings, resumed_from):
    """The content of summary.json."""
    cur = backend.current()
    return {
        "scene": scene.name,
        "scene_file": scene.source_path,
        "status": status,
        "reason": reason,
        "arch": cur["arch"], "device_arch": cur["device_arch"], "precision": cur["precision"],
        "taichi_version": cur["taichi_version"],
        "python": platform.python_version(), "machine": platform.machine(),
        "particles": dict(counts, total=sum(counts.values())),
        "steps": sim.steps,
        "simulated_time": sim.time,
        "wall_time_s": wall,
        "particle_steps_per_s": rate,
        "cg_iterations": {"mean": sim.cg_iterations_total / max(sim.steps, 1), "max": cg_max},
        # what numerics.preconditioner = "auto" resolved to for this run
        "preconditioner": sim.pcg.preconditioner,
        "neighbour_list_builds": sim.list_builds,
        "unconverged_solves": sim.unconverged,
        "removed_particles": sim.removed,
        "frames": outputs.frames,
        "warnings": warnings,
        "probes": {p.name: p.describe() for p in outputs.probes},
        # the mechanical energy budget over the probes.csv rows (taichi_mps.scene.energy)
        "energy": outputs.energy,
        # loads on the named solids (forces.csv; taichi_mps.scene.loads)
        "forces": outputs.forces_summary(),
        # the fluid's momentum balance against gravity and the solids' impulse (scene.loads)
        "momentum": outputs.momentum,
        # each mesh solid's volume on the lattice against the mesh's (scene.loads)
        "solids": outputs.volumes,
        "config": scene_to_dict(scene),
        "resumed_from": resumed_from,
    }
