"""The run directory: what a run folder holds, refusing to mix two runs, resume lookup.

Output folder (``renders/<scene>/`` by default)::

    probes.csv        one row per output interval (t, step, dt, cg_iterations, cg_residual,
                      n_fluid, n_removed, then one column per probe)
    forces.csv        loads on the named solids, one row per solid per output interval
                      (t, name, Fx, Fy[, Fz], Mx, My, Mz; 2D: Mz only)
    summary.json      configuration, backend, counts, timings, solver statistics, status
    particles/        ParaView snapshots: particles_NNNNN.vtp + particles.pvd
    checkpoints/      checkpoint_SSSSSSSSS.npz every checkpoint interval and at any stop
    frames/, video.mp4   from the renderer (see taichi_mps.render), unless disabled
    plots/            probe plots
"""
import os
import shutil
import time

from ..errors import RunError
from ..io import checkpoint as ckpt

OUTPUTS = ("probes.csv", "forces.csv", "summary.json", "video.mp4", "video.gif")
FOLDERS = ("frames", "particles", "checkpoints", "plots")


class RunDir:
    """A run folder.  ``prepare`` is the first thing that touches it, after every check of
    the new run has passed; with ``overwrite`` the old run is moved aside into a hidden
    folder (``.replaced-PID-TIME``), deleted by :meth:`commit` once the new run has ended and
    written its summary, or put back by :meth:`rollback` if the new one fails before its
    first outputs.  A new run killed outright (SIGKILL, power loss) leaves the old one there."""

    def __init__(self, path: str):
        self.path = path
        self.aside = None

    def join(self, *parts) -> str:
        return os.path.join(self.path, *parts)

    def existing(self):
        return [f for f in OUTPUTS + FOLDERS if os.path.exists(self.join(f))]

    def check(self, overwrite: bool, resuming: bool):
        """Refuse to mix two runs in one folder, or a folder that cannot be made (nothing is
        touched)."""
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise RunError(f"--out {self.path}: exists and is not a folder")
        check_folder_name(self.path, "--out")
        existing = self.existing()
        if existing and not resuming and not overwrite:
            raise RunError(f"{self.path} already holds a run ({', '.join(existing)}); pass "
                           f"--overwrite to replace it, --out to write elsewhere, or --resume")

    def prepare(self, overwrite: bool, resuming: bool):
        self.check(overwrite, resuming)
        made = _first_missing(self.path)
        try:
            os.makedirs(self.path, exist_ok=True)
            existing = self.existing()
            if existing and not resuming:
                self.aside = self.join(f".replaced-{os.getpid()}-{int(time.time())}")
                os.makedirs(self.aside)
                for f in existing:
                    os.replace(self.join(f), os.path.join(self.aside, f))
            probe = self.join(f".write-test-{os.getpid()}")
            with open(probe, "w"):
                pass
            os.unlink(probe)
            self._remove_stale_temporaries()
        except OSError as exc:
            self.rollback()
            remove_empty_folders(made, self.path)
            raise RunError(f"--out {self.path}: cannot write the output folder: "
                           f"{exc.strerror or exc}") from None

    def _remove_stale_temporaries(self):
        """The half-written temporaries of a run killed outright (SIGKILL) during an atomic
        write (``.NAME.XXXX.tmp``, ``.frame_NNNNN.png.tmp.png``): one run writes a folder at a
        time, so at this point none is in use."""
        for folder in [self.path] + [self.join(f) for f in FOLDERS]:
            try:
                names = os.listdir(folder)
            except OSError:
                continue
            for name in names:
                if name.startswith(".") and (name.endswith(".tmp") or name.endswith(".tmp.png")) \
                        or name.startswith(".write-test-"):
                    try:
                        os.unlink(os.path.join(folder, name))
                    except OSError:
                        pass

    def commit(self):
        """The new run has ended with its summary: the old one goes."""
        if self.aside is not None:
            shutil.rmtree(self.aside, ignore_errors=True)
            self.aside = None

    def rollback(self):
        """The new run failed before its first outputs: put the old one back."""
        if self.aside is None:
            return
        for f in os.listdir(self.aside):
            dst = self.join(f)
            if os.path.isdir(dst):
                shutil.rmtree(dst, ignore_errors=True)
            elif os.path.exists(dst):
                os.unlink(dst)
            os.replace(os.path.join(self.aside, f), dst)
        os.rmdir(self.aside)
        self.aside = None


def check_folder_name(path: str, what: str):
    """Refuse a folder path the file system cannot hold (a name over its NAME_MAX bytes, the
    whole over PATH_MAX) before any part of it is made."""
    full = os.path.abspath(path)
    anchor = full
    while not os.path.exists(anchor):
        anchor = os.path.dirname(anchor)
    try:
        name_max, path_max = os.pathconf(anchor, "PC_NAME_MAX"), os.pathconf(anchor, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    long = [p for p in full.split(os.sep) if len(os.fsencode(p)) > name_max]
    if long:
        raise RunError(f"{what} {_short(path)}: the name {long[0][:40]!r}... is {len(os.fsencode(long[0]))} bytes long, "
                       f"over the {name_max} a file name may have here")
    if len(os.fsencode(full)) + 64 > path_max:   # room for the run's own files inside it
        raise RunError(f"{what} {_short(path)}: the path is {len(os.fsencode(full))} bytes long; the run's files "
                       f"inside it would pass the {path_max} a path may have here")


def _short(path, most=120):
    return path if len(path) <= most else f"{path[:60]}...{path[-40:]}"


def _first_missing(path):
    """The topmost folder of ``path`` that does not exist yet (None if it all does)."""
    full, missing = os.path.abspath(path), None
    while not os.path.exists(full):
        missing, full = full, os.path.dirname(full)
    return missing


def remove_empty_folders(top, path):
    """Remove the folders made for ``path`` from ``top`` (see :func:`_first_missing`) down,
    as far as they are empty."""
    if top is None:
        return
    full = os.path.abspath(path)
    while len(full) >= len(top):
        try:
            os.rmdir(full)
        except OSError:
            return
        full = os.path.dirname(full)


def find_resume(resume: str, warn=None):
    """(path, data) of the checkpoint ``--resume`` names: a file, or a run folder's newest
    checkpoint that loads (newer unreadable ones are skipped with a warning)."""
    if os.path.isdir(resume):
        folder = os.path.join(resume, "checkpoints")
        if not ckpt.all_in(folder):
            raise RunError(f"--resume {resume}: no checkpoints/checkpoint_*.npz in that folder")
        path, data = ckpt.latest_valid(folder, warn)
        if path is None:
            raise RunError(f"--resume {resume}: none of the checkpoints in {folder} can be read")
        return path, data
    if not os.path.isfile(resume):
        raise RunError(f"--resume {resume}: no such checkpoint file")
    try:
        return resume, ckpt.load(resume)
    except ckpt.CheckpointError as exc:
        raise RunError(f"--resume: {exc}") from None
