"""Probe histories to PNG plots (matplotlib, the optional ``[plot]`` extra)."""
import os

from ..io import forces_csv, probes_csv


class PlotsUnavailable(RuntimeError):
    pass


class NotARun(ValueError):
    """A run folder whose summary.json cannot be read."""


def plot_run(run_dir, out_dir=None):
    """One PNG per probe column of ``run_dir/probes.csv``, with its reference if declared."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotsUnavailable("plots need matplotlib: pip install 'taichi_mps[plot]'") from None
    import json

    csv = os.path.join(run_dir, "probes.csv")
    if not os.path.isfile(csv):
        raise FileNotFoundError(f"{run_dir}: no probes.csv")
    cols = probes_csv.read(csv)
    meta = {}
    summ = os.path.join(run_dir, "summary.json")
    if os.path.isfile(summ):
        try:
            with open(summ) as fh:
                meta = json.load(fh).get("probes", {})
            if not isinstance(meta, dict):
                raise TypeError("'probes' is not a table")
        except (ValueError, AttributeError, TypeError) as exc:
            raise NotARun(f"{summ}: not a run summary ({type(exc).__name__}: {exc})") from None
    out_dir = out_dir or os.path.join(run_dir, "plots")
    os.makedirs(out_dir, exist_ok=True)
    written = []
    names = [c for c in cols if c not in probes_csv.RESERVED]
    written.append(_diagnostics(plt, cols, out_dir))
    for name in names:
        fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
        ax.plot(cols["t"], cols[name], lw=1.2, label=name)
        ref = meta.get(name, {}).get("reference")
        if ref is not None:
            ax.axhline(ref, color="k", ls="--", lw=1, label=f"reference {ref:g}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{name} ({meta.get(name, {}).get('kind', '')})")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        path = os.path.join(out_dir, f"{name}.png")
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    fcsv = os.path.join(run_dir, "forces.csv")
    if os.path.isfile(fcsv):
        for name, fc in forces_csv.read(fcsv).items():
            written.append(_loads(plt, name, fc, out_dir))
    return written


def _loads(plt, name, cols, out_dir):
    """Force components and moment of one named solid against time."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), dpi=110, sharex=True)
    for c in ("Fx", "Fy", "Fz"):
        if c in cols:
            axes[0].plot(cols["t"], cols[c], lw=1.2, label=c)
    for c in ("Mx", "My", "Mz"):
        if c in cols:
            axes[1].plot(cols["t"], cols[c], lw=1.2, label=c)
    axes[0].set_ylabel("force [N] (2D: N/m)")
    axes[1].set_ylabel("moment [N m] (2D: N m/m)")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(f"pressure load on {name}")
    fig.tight_layout()
    path = os.path.join(out_dir, f"forces_{name}.png")
    fig.savefig(path)
    plt.close(fig)
    return path


def _diagnostics(plt, cols, out_dir):
    """One figure of the energy budget and particle-quality columns."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), dpi=110, sharex=True)
    t = cols["t"]
    if "energy_growth" in cols:
        axes[0].plot(t, [100 * g for g in cols["energy_growth"]], lw=1.2)
        axes[0].axhline(0.0, color="k", lw=0.8)
        axes[0].set_ylabel("E - E0 [% of releasable]")
    if "speed_ratio" in cols:
        axes[1].plot(t, cols["speed_ratio"], lw=1.2)
        axes[1].set_ylabel("max |u| / sqrt(2gH)")
    for c in ("surface_fraction", "spray_fraction", "close_fraction"):
        if c in cols:
            axes[2].plot(t, cols[c], lw=1.2, label=c)
    axes[2].set_ylabel("fraction of fluid")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    path = os.path.join(out_dir, "diagnostics.png")
    fig.savefig(path)
    plt.close(fig)
    return path
