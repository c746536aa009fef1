"""The run directory: what a run folder holds, refusing to mix two runs, resume lookup.

Output folder (``renders/<scene>/`` by default)::

    probes.csv        one row per output interval (t, step, dt, cg_iterations, cg_residual,
                      n_fluid, n_removed, then one column per probe)
    summary.json      configuration, backend, counts, timings, solver statistics, status
    particles/        ParaView snapshots: particles_NNNNN.vtp + particles.pvd
    checkpoints/      checkpoint_SSSSSSSSS.npz every checkpoint interval and at any stop
    frames/, video.mp4   from the renderer (see taichi_mps.render), unless disabled
    plots/            probe plots
"""
import os
import shutil

from ..errors import RunError
from ..io import checkpoint as ckpt

OUTPUTS = ("probes.csv", "summary.json", "video.mp4", "video.gif")
FOLDERS = ("frames", "particles", "checkpoints", "plots")


class RunDir:
    def __init__(self, path: str):
        self.path = path

    def join(self, *parts) -> str:
        return os.path.join(self.path, *parts)

    def existing(self):
        return [f for f in OUTPUTS + FOLDERS if os.path.exists(self.join(f))]

    def prepare(self, overwrite: bool, resuming: bool):
        """Refuse to mix two runs in one folder; ``overwrite`` clears the old one first."""
        existing = self.existing()
        if existing and not resuming:
            if not overwrite:
                raise RunError(f"{self.path} already holds a run ({', '.join(existing)}); pass "
                               f"--overwrite to replace it, --out to write elsewhere, or --resume")
            for f in existing:
                path = self.join(f)
                shutil.rmtree(path) if os.path.isdir(path) else os.unlink(path)
        os.makedirs(self.path, exist_ok=True)


def resolve_resume(resume: str) -> str:
    """The checkpoint file ``--resume`` names: a file, or a run folder's latest checkpoint."""
    path = resume
    if os.path.isdir(resume):
        path = ckpt.latest(os.path.join(resume, "checkpoints"))
        if path is None:
            raise RunError(f"--resume {resume}: no checkpoints/checkpoint_*.npz in that folder")
    if not os.path.isfile(path):
        raise RunError(f"--resume {resume}: no such checkpoint file")
    return path
