"""The program a user would write instead: MPS in numpy/scipy, timed beside taichi_mps.

    python benchmarks/numpy_baseline.py [--scene dam_break_2d] [--steps 50] [--warmup 5] [--rounds 2]

Koshizuka & Oka's semi-implicit MPS (1996) on the scene's own particles (``scene.build``: the same
geometry and l0) with its dt: a kd-tree pair search every step (``scipy.spatial.cKDTree``), the
viscous and gravity step, the number density, the free surface (n* < 0.97 n0), the PPE with the
pnd source (gamma 0.2) assembled as a sparse matrix and solved by Jacobi-preconditioned CG
(``scipy.sparse.linalg.cg``) to the tolerance taichi_mps's solve uses, and the standard pressure
gradient with the minimum-pressure p-hat.  No collision, no shifting: less work per step than
either taichi_mps method.  Beside it, alternating, ``bench.run_case`` of the scene with
``--method`` (default: the package default).  Prints ms/step of both.  Needs scipy, which the
package itself does not use (``pip install scipy``).
"""
import argparse
import os
import statistics
import sys
import time

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import LinearOperator, cg
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

FLUID, WALL, DUMMY = 0, 1, 2   # taichi_mps.state.Kind


class NumpyMPS:
    def __init__(self, x, kind, l0, dt, rho=1000.0, nu=1e-6, g=9.81, tol=1e-9):
        self.x = x.astype(float).copy()
        self.v = np.zeros_like(self.x)
        self.kind = kind
        self.d = x.shape[1]
        self.l0, self.dt, self.rho, self.nu, self.tol = l0, dt, rho, nu, tol
        self.g = np.zeros(self.d)
        self.g[-1] = -g
        self.re_nd, self.re_grad, self.re_lap = 2.1 * l0, 2.1 * l0, 3.1 * l0
        # lattice constants n0 and lambda on the ideal lattice
        r = np.arange(-4, 5) * l0
        grid = np.stack(np.meshgrid(*[r] * self.d, indexing="ij"), -1).reshape(-1, self.d)
        dist = np.linalg.norm(grid, axis=1)
        dist = dist[dist > 0]

        def w(d, re):
            return np.where(d < re, re / np.maximum(d, 1e-30) - 1.0, 0.0)
        self.n0_nd = w(dist, self.re_nd).sum()
        self.n0_lap = w(dist, self.re_lap).sum()
        self.n0_grad = w(dist, self.re_grad).sum()
        self.lam = (w(dist, self.re_lap) * dist ** 2).sum() / self.n0_lap
        self.fluid = kind == FLUID
        self.solve_set = kind != DUMMY

    def pairs(self, re):
        tree = cKDTree(self.x)
        p = tree.query_pairs(re, output_type="ndarray")
        i, j = np.concatenate([p[:, 0], p[:, 1]]), np.concatenate([p[:, 1], p[:, 0]])
        rij = self.x[j] - self.x[i]
        r = np.linalg.norm(rij, axis=1)
        return i, j, rij, r

    def step(self):
        dt, n = self.dt, len(self.x)
        # explicit: viscosity (Laplacian over every kind, walls at rest) and gravity
        i, j, rij, r = self.pairs(self.re_lap)
        wl = self.re_lap / r - 1.0
        lap = np.zeros_like(self.v)
        np.add.at(lap, i, (wl[:, None] * (self.v[j] - self.v[i])))
        lap *= 2 * self.d / (self.lam * self.n0_lap)
        acc = self.nu * lap + self.g
        self.v[self.fluid] += dt * acc[self.fluid]
        self.x[self.fluid] += dt * self.v[self.fluid]
        # number density and free surface at r*
        i, j, rij, r = self.pairs(self.re_lap)
        near = r < self.re_nd
        nd = np.bincount(i[near], weights=self.re_nd / r[near] - 1.0, minlength=n)
        active = self.solve_set & (nd >= 0.97 * self.n0_nd)
        # PPE: c [(sum_S w) p_i - sum_U w p_j] = -b_i on the active rows
        c = 2 * self.d / (self.lam * self.n0_lap)
        wl = self.re_lap / r - 1.0
        s = self.solve_set[j] & active[i]
        diag = np.bincount(i[s], weights=c * wl[s], minlength=n)
        u = s & active[j]
        idx = np.flatnonzero(active)
        pos = -np.ones(n, int)
        pos[idx] = np.arange(len(idx))
        A = coo_matrix((np.concatenate([diag[idx], -c * wl[u]]),
                        (np.concatenate([pos[idx], pos[i[u]]]), np.concatenate([pos[idx], pos[j[u]]]))),
                       shape=(len(idx), len(idx))).tocsr()
        b = 0.2 * self.rho / dt ** 2 * (nd[idx] - self.n0_nd) / self.n0_nd
        p = np.zeros(n)
        if len(idx) and np.any(b):
            inv = 1.0 / A.diagonal()
            M = LinearOperator(A.shape, matvec=lambda z: inv * z)
            sol, info = cg(A, b, rtol=self.tol, atol=0.0, M=M, maxiter=2000)
            p[idx] = np.maximum(sol, 0.0)
        # standard pressure gradient with p-hat (the neighbourhood's minimum), fluid only
        g = r < self.re_grad
        gi, gj, grij, gr = i[g], j[g], rij[g], r[g]
        m = self.solve_set[gj]
        gi, gj, grij, gr = gi[m], gj[m], grij[m], gr[m]
        phat = p.copy()
        np.minimum.at(phat, gi, p[gj])
        wg = self.re_grad / gr - 1.0
        term = ((p[gj] - phat[gi]) / gr ** 2 * wg)[:, None] * grij
        grad = np.zeros_like(self.v)
        np.add.at(grad, gi, term)
        grad *= self.d / self.n0_grad
        du = -dt / self.rho * grad
        self.v[self.fluid] += du[self.fluid]
        self.x[self.fluid] += dt * du[self.fluid]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="dam_break_2d")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--method", default="default")
    a = ap.parse_args()
    from taichi_mps import backend
    from taichi_mps.app.bench import run_case
    from taichi_mps.scene.build import build
    from taichi_mps.scene.catalog import resolve_scene
    from taichi_mps.scene.schema import load_scene

    backend.init("cpu", "f64", quiet=True)
    scene = load_scene(resolve_scene(a.scene), [f"numerics.method={a.method}"])
    b = build(scene)
    x, kind, params = b.x, b.kind, b.params

    class SceneCase:   # bench.run_case's case interface, for a shipped scene as it is
        name, l0, method, overrides = a.scene, params.l0, a.method, ()

        def make(self):
            return x, kind, params, scene.domain.lo, scene.domain.hi

    ours, theirs = [], []
    for r in range(a.rounds):
        sim = NumpyMPS(x, kind, params.l0, params.dt, params.rho, params.nu, abs(params.gravity[-1]),
                       params.tolerance("f64"))
        for _ in range(a.warmup):
            sim.step()
        t0 = time.perf_counter()
        for _ in range(a.steps):
            sim.step()
        ms = (time.perf_counter() - t0) / a.steps * 1e3
        theirs.append(ms)
        res = run_case(SceneCase(), a.steps, a.warmup)
        ours.append(res["ms_per_step"])
        print(f"round {r + 1}: numpy/scipy {ms:.2f} ms/step, taichi_mps {a.method} {res['ms_per_step']:.2f} "
              f"ms/step ({len(x)} particles, dt {params.dt:g} s)", flush=True)
    n = len(x)
    print(f"\n{a.scene}, {n} particles: numpy/scipy best {min(theirs):.2f} / median {statistics.median(theirs):.2f} "
          f"ms/step; taichi_mps {a.method} best {min(ours):.2f} / median {statistics.median(ours):.2f}; "
          f"ratio best {min(theirs) / min(ours):.2f}x, median {statistics.median(theirs) / statistics.median(ours):.2f}x")


if __name__ == "__main__":
    main()
