"""Probe histories to PNG plots (matplotlib, the optional ``[plot]`` extra)."""
import os

from ..io import probes_csv


class PlotsUnavailable(RuntimeError):
    pass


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
        with open(summ) as fh:
            meta = json.load(fh).get("probes", {})
    out_dir = out_dir or os.path.join(run_dir, "plots")
    os.makedirs(out_dir, exist_ok=True)
    written = []
    names = [c for c in cols if c not in probes_csv.BASE_COLUMNS]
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
    return written
