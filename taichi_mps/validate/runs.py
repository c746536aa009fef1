"""Running one validation case into its folder, or reading a finished run there back."""
import dataclasses
import json
import os

from ..io import probes_csv


def run_scene(scene, out_dir, execute, reuse=False, ignore=("source_path",)):
    """Run ``scene`` into ``out_dir`` with ``execute(scene, out_dir) -> summary``; returns
    (probes.csv columns, summary).

    With ``reuse``, a finished run already there with the same configuration (as recorded
    in its summary.json, the top-level keys in ``ignore`` left out) is read instead; a run
    there with another configuration is not overwritten but moved aside to
    ``<out_dir>.stale`` (``.stale-2``, ... when taken), so that a long run is not lost to a
    changed setting."""
    summ = reusable(scene, out_dir, reuse, ignore)
    if summ is None:
        summ = execute(scene, out_dir)
    return probes_csv.read(os.path.join(out_dir, "probes.csv")), summ


def reusable(scene, out_dir, reuse, ignore=("source_path",)):
    """With ``reuse``, the summary of the finished run in ``out_dir`` with this configuration
    (:func:`finished`), or None after moving a run of another one aside (:func:`keep_aside`);
    without, None: the caller runs the scene into ``out_dir``."""
    if not reuse:
        return None
    summ = finished(scene, out_dir, ignore)
    if summ is None:
        keep_aside(out_dir)
    return summ


def keep_aside(out_dir):
    """Move a folder holding a run (its summary.json) to the first free ``<out_dir>.stale``,
    ``.stale-2``, ...; returns the new path, or None when there is no run to keep."""
    if not os.path.isfile(os.path.join(out_dir, "summary.json")):
        return None
    base = os.path.normpath(out_dir) + ".stale"
    dest, k = base, 1
    while os.path.exists(dest):
        k += 1
        dest = f"{base}-{k}"
    os.replace(out_dir, dest)
    print(f"{out_dir}: the run there has another configuration; kept as {dest}")
    return dest


def finished(scene, out_dir, ignore=("source_path",)):
    """The summary of a completed, diverged or interrupted run in ``out_dir`` with this
    scene's configuration, else None.

    With ``health`` in ``ignore`` (the section decides when a run stops, not what it
    computes), a completed run counts only if its smallest dt stayed above this scene's
    dt-collapse limit, i.e. it would have completed under it too."""
    try:
        with open(os.path.join(out_dir, "summary.json")) as fh:
            summ = json.load(fh)
        cols = probes_csv.read(os.path.join(out_dir, "probes.csv"))
    except (OSError, ValueError):
        return None
    mine = json.loads(json.dumps(dataclasses.asdict(scene), default=str))
    same = {k: v for k, v in mine.items() if k not in ignore} == \
        {k: v for k, v in summ.get("config", {}).items() if k not in ignore}
    if not same or summ.get("status") not in ("completed", "completed_with_warnings", "diverged", "interrupted"):
        return None
    if "health" in ignore and summ["status"] in ("completed", "completed_with_warnings") and \
            min(t for t in cols["dt"] if t > 0) < scene.health.min_dt_ratio * scene.numerics.dt:
        return None
    return summ


def max_energy_growth(cols):
    """The largest finite ``energy_growth`` of a run's probes.csv columns (NaN where the
    scene has no releasable energy, or the column is absent)."""
    growth = [g for g in cols.get("energy_growth", []) if g == g]
    return max(growth) if growth else float("nan")
