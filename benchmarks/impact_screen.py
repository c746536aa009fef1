"""Lobovsky's sensor-1 impact over realisations, read beside the surge front that decides it.

    python benchmarks/impact_screen.py [--l0 0.01] [--seeds 1,2,3,4,5,6] [--end-time 0.6]
        [--jobs 2] [--out DIR] [--set KEY=VALUE ...]

Runs ``python -m taichi_mps sweep lobovsky_2014 --vary particles.seed=SEEDS --set
particles.jitter=1e-4 --end-time 0.6`` (one thread per run; the impact comes at t = 0.43 s,
so 0.6 s gives the same impact figure as the full 2.5 s run at a quarter of its cost) and
prints, per realisation: the status, the impact error of ``validate lobovsky`` (first
T = t sqrt(g/H) with p > 0.5 rho g H on sensor 1, against the measured T; sweep.csv's
``ref_impact_error``), the surge's leading particle x at T = 1.4 and 2.4 (probe ``front``),
the largest energy growth and speed ratio; then the means and how many impacts lie within 3%.

Why the front: at 10 mm the impact figure is decided by whether one sample of sensor 1 crosses
0.5 rho g H while the jet's tip reaches it (README, Validation), so it scatters by up to 4
points over realisations; the leading particle's x shortly before the impact scatters by
1-13 mm and orders methods as their mean impact does (README: "The lag is the front's").
"""
import argparse
import csv
import os
import subprocess
import sys
import tempfile

import numpy as np

T_FRONT = (1.4, 2.4)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--l0", type=float, default=0.01)
    ap.add_argument("--seeds", default="1,2,3,4,5,6")
    ap.add_argument("--end-time", type=float, default=0.6)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None, help="sweep folder (default: a temporary one)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="impact_screen_")
    cmd = [sys.executable, "-m", "taichi_mps", "sweep", "lobovsky_2014", "--vary", f"particles.seed={a.seeds}",
           "--set", "particles.jitter=1e-4", "--set", f"particles.l0={a.l0}", "--end-time", str(a.end_time),
           "--jobs", str(a.jobs), "--threads-per-run", "1", "--out", out]
    for s in a.set:
        cmd += ["--set", s]
    rc = subprocess.run(cmd).returncode
    if rc != 0:
        sys.exit(rc)

    from taichi_mps.io.probes_csv import read
    from taichi_mps.validate.lobovsky import G, H

    with open(os.path.join(out, "sweep.csv")) as fh:
        rows = list(csv.DictReader(fh))
    print(f"lobovsky_2014, l0 = {a.l0:g} m, to {a.end_time:g} s, --set {' '.join(a.set) or '(none)'}; {out}")
    print("run                  status                   impact   front T=1.4  T=2.4   energy   speed")
    imps, fronts = [], []
    for r in rows:
        cols = read(os.path.join(out, r["run"], "probes.csv"))
        T = np.asarray(cols["t"], float) * np.sqrt(G / H)
        front = [float(np.interp(t, T, np.asarray(cols["front"], float))) if T[-1] >= t else float("nan")
                 for t in T_FRONT]
        imp = float(r.get("ref_impact_error") or "nan")
        imps.append(imp)
        fronts.append(front)
        print(f"{r['run']:20s} {r['status']:24s} {100 * imp:+5.1f}%  {front[0]:9.3f} {front[1]:7.3f}   "
              f"{100 * float(r['energy_growth_max']):+.2f}%  {float(r['speed_ratio_max']):5.2f}")
    imps, fronts = np.array(imps), np.array(fronts)
    print(f"mean impact {100 * np.nanmean(imps):+.1f}% (within 3%: {int(np.sum(np.abs(imps) <= 0.03))} of {len(imps)}); "
          f"front at T = {T_FRONT[0]:g}: {np.nanmean(fronts[:, 0]):.3f} m, at T = {T_FRONT[1]:g}: "
          f"{np.nanmean(fronts[:, 1]):.3f} m (sd {np.nanstd(fronts[:, 1]):.3f})")


if __name__ == "__main__":
    main()
