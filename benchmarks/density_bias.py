"""The disorder bias of a number density: how much random particle displacements raise it.

A density anchored to its lattice value n0 (the pnd term of the PPE source) makes a disordered
fluid expand until n is n0 again; with gravity the expansion raises the fluid's potential
energy (docs/studies/2026-12-23-sloshing-energy.md).  For each weight and radius this prints,
over the interior of a jittered square (2D) lattice, the mean density's rise under Gaussian
displacements of sigma l0, and that rise divided by the density's rise under a uniform 0.1%
linear compression: the linear expansion, in 0.1%, that brings the disordered density back to
n0.  `python benchmarks/density_bias.py [--side 60] [--seed 1]` (seconds).
"""
import argparse

import numpy as np
from scipy.spatial import cKDTree

WEIGHTS = {
    "mps (re/r - 1)": lambda r, re: re / r - 1.0,
    "wendland C2": lambda r, re: (1 - r / re) ** 4 * (1 + 4 * r / re),
}


def mean_density(x, inner, w, re):
    tree = cKDTree(x)
    out = []
    for i, js in zip(np.flatnonzero(inner), tree.query_ball_point(x[inner], re)):
        r = np.linalg.norm(x[js] - x[i], axis=1)
        r = r[r > 0]
        out.append(w(r, re).sum())
    return float(np.mean(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    g = np.stack(np.meshgrid(np.arange(a.side), np.arange(a.side), indexing="ij"), -1).reshape(-1, 2).astype(float)
    inner = np.all((g > 10) & (g < a.side - 11), axis=1)
    rng = np.random.default_rng(a.seed)
    jitters = {s: g + rng.normal(0.0, s, g.shape) for s in (0.02, 0.05, 0.1)}
    print(f"{'weight':16s} {'re/l0':>5s} {'per 0.1% compression':>21s}   rise of n (expansion that restores n0, in 0.1%) at sigma/l0 =")
    for name, w in WEIGHTS.items():
        for re in (2.1, 3.1, 4.0):
            n0 = mean_density(g, inner, w, re)
            comp = mean_density(g * 0.999, inner, w, re) / n0 - 1
            cells = []
            for s, x in jitters.items():
                rise = mean_density(x, inner, w, re) / n0 - 1
                cells.append(f"{s:g}: {100 * rise:+.3f}% ({rise / comp:.2f})")
            print(f"{name:16s} {re:5.1f} {100 * comp:+20.3f}%   " + "   ".join(cells))


if __name__ == "__main__":
    main()
