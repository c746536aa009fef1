"""Re-read a finished run's water-level gauges from its particle snapshots, in every reading
(``level`` contiguous, highest, depth), without running it again; with ``--spheric2``, the
RMS of each against the SPHERIC test 2 measurement at the snapshots' times.

    python benchmarks/gauges_from_snapshots.py RUN_DIR [--spheric2]

RUN_DIR: a run folder with ``particles/particles.pvd`` (``run.snapshot_interval`` > 0) and
``summary.json``; its gauges are the scene's ``water_level`` probes as recorded there (those
of level ``depth`` skipped as copies: every gauge is read all three ways here).  The snapshots are
sparser than probes.csv (dam_break_3d: 0.05 s against 0.01 s), so the RMS differs from the
harness's by the sampling; compare readings with each other, not with the report.
"""
import argparse
import json
import os

import numpy as np


def main():
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("run_dir")
    a.add_argument("--spheric2", action="store_true", help="score against the SPHERIC test 2 measurement")
    args = a.parse_args()
    from taichi_mps.io.vtk import read_pvd, read_vtp
    from taichi_mps.scene.probes import WATER_LEVELS as LEVELS, Probe
    from taichi_mps.scene.schema import Probe as ProbeCfg

    summ = json.load(open(os.path.join(args.run_dir, "summary.json")))
    cfg = summ["config"]
    l0, dim = float(cfg["particles"]["l0"]), int(cfg["particles"]["dim"])
    gauges = {p["name"]: p["x"] for p in cfg["probe"] if p["kind"] == "water_level" and p["level"] != "depth"}
    entries = read_pvd(os.path.join(args.run_dir, "particles", "particles.pvd"))
    first = read_vtp(entries[0][1])
    probes = {(g, lev): Probe(ProbeCfg(name=g, kind="water_level", x=list(x), level=lev), l0, dim,
                              cfg["physics"]["rho"], first["Points"][:, :dim], first["kind"],
                              re_nd=cfg["numerics"]["re_nd"], beta=cfg["numerics"]["beta"])
              for g, x in gauges.items() for lev in LEVELS}
    t = np.array([e[0] for e in entries])
    h = {k: np.empty(len(entries)) for k in probes}
    for i, (_, path) in enumerate(entries):
        d = read_vtp(path)
        snap = {"x": d["Points"][:, :dim], "kind": d["kind"]}
        for k, pr in probes.items():
            h[k][i] = pr(snap)
    print(f"{args.run_dir}: {len(entries)} snapshots, t = {t[0]:g}..{t[-1]:g} s, l0 = {l0:g} m")
    if args.spheric2:
        from taichi_mps.validate import spheric2
        exp = spheric2.read_csv(spheric2.reference_file())
        for g in gauges:
            if g not in spheric2.GAUGES:
                continue
            ref = np.interp(t, exp["t_s"], exp[spheric2.GAUGES[g]])
            early = t <= 2.0
            print(f"{g}: " + "  ".join(
                f"{lev} RMS {spheric2.rms_error(t, h[(g, lev)], t, ref):.4f} m "
                f"(0-2 s {spheric2.rms_error(t, h[(g, lev)], t[early], ref[early]):.4f})" for lev in LEVELS))
    else:
        for g in gauges:
            print(f"{g}: " + "  ".join(f"{lev} mean {h[(g, lev)].mean():.4f} m max {h[(g, lev)].max():.4f}"
                                       for lev in LEVELS))


if __name__ == "__main__":
    main()
