"""Gradient accuracy, Iribe & Nakaza §4(1) (their Figs. 3 and 4).

61 x 61 particles at spacing l0 = 0.33 m, regular and randomly perturbed (uniform in
+-0.2 l0 per axis, seed 0); fields P = rho g y (exact dP/dy = 9800) and v = cos sqrt(x^2+y^2)
on the block [0, 19.8]^2.  For the standard (eq. 1) and corrected (eq. 17) gradients: the
y-derivative at every particle against the exact value, max and RMS error split into
interior particles and boundary particles (within re = 2.1 l0 of the block's edge); the
same in 3D on a 21^3 block; an amplitude sweep 0..0.4 l0; and the convergence order of the
nonlinear-field error as l0 is halved three times on the same block.
"""
import numpy as np

from ..solver import ops
from .report import Report

RHO_G = 1000.0 * 9.8
AMPLITUDE = 0.2
SEED = 0


def block(dim, n, l0, amplitude=0.0, seed=SEED):
    g = np.arange(n) * l0
    x = np.stack(np.meshgrid(*([g] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    if amplitude:
        x = x + np.random.default_rng(seed).uniform(-amplitude, amplitude, x.shape) * l0
    return x


def boundary(x, l0, depth=2.1):
    lo, hi = x.min(0), x.max(0)
    return np.any((x - lo < depth * l0) | (hi - x < depth * l0), axis=1)


def fields(x):
    """(name, values, exact d/dy, scale for relative errors) of the two test fields."""
    r = np.sqrt((x ** 2).sum(1))
    ey = -np.sin(r) * x[:, 1] / np.where(r > 0, r, 1.0)
    return [("P = rho g y", RHO_G * x[:, 1], np.full(len(x), RHO_G), RHO_G),
            ("v = cos r", np.cos(r), ey, 1.0)]


def errors(x, l0, method):
    """{field: (rel. error per particle, boundary mask)} of the y-derivative."""
    out = {}
    edge = boundary(x, l0)
    for name, val, exact, scale in fields(x):
        g = ops.gradient(x, val, l0, re_ratio=2.1, method=method)
        out[name] = (np.abs(g[:, 1] - exact) / scale, edge, g[:, 1])
    return out


def stats(err, edge):
    def s(e):
        return (float(e.max()), float(np.sqrt((e ** 2).mean()))) if e.size else (float("nan"),) * 2

    return s(err[~edge]) + s(err[edge])


def run(out_dir, quick=False, plots=True):
    rep = Report(out_dir, "Gradient accuracy (Iribe & Nakaza §4(1), Figs. 3-4)")
    l0 = 0.33
    rep.text(f"Block of 61 x 61 particles, l0 = {l0} m; perturbed arrangement: uniform +-{AMPLITUDE} l0 "
             f"per axis, numpy seed {SEED}. Relative errors of d/dy: |error| / 9800 for P, "
             f"|error| / max|dv/dy| = |error| / 1 for v. Boundary = within 2.1 l0 of the block's edge.")
    rows = []
    headline = {}
    for dim, n in ((2, 61), (3, 21 if not quick else 11)):
        for arr, amp in (("regular", 0.0), ("random", AMPLITUDE)):
            x = block(dim, n, l0, amp)
            for method in ("standard", "corrected"):
                for fname, (err, edge, _) in errors(x, l0, method).items():
                    st = stats(err, edge)
                    rows.append([f"{dim}D {n}^{dim}", arr, method, fname] + [f"{v:.3g}" for v in st])
                    headline[(dim, arr, method, fname)] = st
    rep.table("Max and RMS relative error of the y-derivative",
              ["block", "arrangement", "gradient", "field", "interior max", "interior RMS",
               "boundary max", "boundary RMS"], rows)

    # amplitude sweep (2D)
    amps = [0.0, 0.05, 0.1, 0.2, 0.3, 0.4]
    sweep = []
    for a in amps:
        x = block(2, 61, l0, a)
        row = [f"{a:g}"]
        for method in ("standard", "corrected"):
            e = errors(x, l0, method)
            for fname in ("P = rho g y", "v = cos r"):
                err, edge, _ = e[fname]
                row.append(f"{np.sqrt((err ** 2).mean()):.3g}")
        sweep.append(row)
    rep.table("Amplitude sweep (2D, RMS relative error over all particles)",
              ["amplitude / l0", "standard P", "standard v", "corrected P", "corrected v"], sweep)

    # convergence of the nonlinear error, same physical block, l0 halved three times
    conv = []
    prev = None
    for k in range(4 if not quick else 3):
        h = l0 / 2 ** k
        n = 60 * 2 ** k + 1
        x = block(2, n, h, AMPLITUDE)
        row = [f"{h:.5g}", str(n * n)]
        errs = []
        for method in ("standard", "corrected"):
            err, edge, _ = errors(x, h, method)["v = cos r"]
            errs += [np.sqrt((err[~edge] ** 2).mean()), np.sqrt((err ** 2).mean())]
        row += [f"{e:.3g}" for e in errs]
        if prev is not None:
            row += [f"{np.log2(p / e):.2f}" for p, e in zip(prev, errs)]
        else:
            row += [""] * 4
        prev = errs
        conv.append(row)
    rep.table("Convergence of the v = cos r error (perturbed +-0.2 l0, same 19.8 m block)",
              ["l0", "particles", "std interior RMS", "std all RMS", "corr interior RMS", "corr all RMS",
               "order", "order", "order", "order"], conv)

    # the targets, checked
    lin = max(headline[(d, a, "corrected", "P = rho g y")][i] for d in (2, 3)
              for a in ("regular", "random") for i in (0, 2))
    s_rnd = headline[(2, "random", "standard", "v = cos r")]
    c_rnd = headline[(2, "random", "corrected", "v = cos r")]
    ratio_int = s_rnd[1] / c_rnd[1]
    ratio_edge = s_rnd[3] / c_rnd[3]
    checks = [
        ["corrected linear-field error, all particles, 2D + 3D, both arrangements", f"{lin:.2g}",
         "<= 1e-10", "met" if lin <= 1e-10 else "NOT met"],
        ["standard, regular, boundary max (P)", f"{headline[(2, 'regular', 'standard', 'P = rho g y')][2]:.3g}",
         "large (paper: wrong at the boundary)", ""],
        ["standard, random, interior RMS (P)", f"{headline[(2, 'random', 'standard', 'P = rho g y')][1]:.3g}",
         "large (paper: wrong everywhere)", ""],
        ["nonlinear RMS ratio standard/corrected, random, interior", f"{ratio_int:.2f}", ">= 10",
         "met" if ratio_int >= 10 else "NOT met"],
        ["nonlinear RMS ratio standard/corrected, random, boundary", f"{ratio_edge:.2f}", ">= 10",
         "met" if ratio_edge >= 10 else "NOT met"],
    ]
    rep.table("Targets", ["quantity", "measured", "target", ""], checks)
    rep.text("The nonlinear ratio is bounded by the truncation error that both gradients share: on "
             "the regular lattice their interior errors are identical, and the corrected gradient "
             "removes only the arrangement error (see the amplitude sweep: the ratio grows with the "
             "perturbation). At l0 = 0.33 m on cos r the shared truncation error is about 1% of "
             "max|dv/dy|, which caps the ratio near 5 at +-0.2 l0.")
    if plots:
        _plots(rep, l0)
    rep.write()
    return rep, checks


def _plots(rep, l0):
    plt = rep.pyplot()
    if plt is None:
        return
    for fname, tag in (("P = rho g y", "linear"), ("v = cos r", "nonlinear")):
        fig, axes = plt.subplots(2, 2, figsize=(9, 8), dpi=100, constrained_layout=True)
        for r, (arr, amp) in enumerate((("regular", 0.0), ("random", AMPLITUDE))):
            x = block(2, 61, l0, amp)
            for c, method in enumerate(("standard", "corrected")):
                err, edge, g = errors(x, l0, method)[fname]
                ax = axes[r, c]
                sc = ax.scatter(x[:, 0], x[:, 1], c=np.log10(np.maximum(err, 1e-16)), s=5,
                                cmap="viridis", vmin=-16 if tag == "linear" else -4, vmax=0)
                ax.set_title(f"{method}, {arr}: log10 rel. error", fontsize=9)
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
        fig.colorbar(sc, ax=axes, shrink=0.7)
        fig.suptitle(f"d/dy of {fname} on 61 x 61 particles")
        rep.figure(fig, f"gradient_{tag}.png", f"Error maps, {fname}")
        plt.close(fig)


def headline(checks):
    """The summary table's rows (:mod:`.summary`): the corrected gradient on linear fields."""
    lin = checks[0]
    return [("exact d/dy of P = rho g y", "corrected gradient, max relative error, every particle, 2D + 3D, "
             "regular and random", lin[1], "<= 1e-10", lin[3] == "met")]
