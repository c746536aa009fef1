"""Realisations of one flow: the same scene with every fluid particle moved by up to
JITTER l0 from its site (``particles.jitter``), one seed each.

An impact time is a chaotic event -- which single-sample pressure spike first crosses a
threshold as a jet's tip reaches a sensor -- and one run is one draw of it; the spread over a
few realisations says how far a single run's figure can be trusted
(docs/studies/2026-12-23-default-method.md, "The impact time is one realisation").  The displacement is far below anything the flow resolves.
"""
import numpy as np

JITTER = 1e-4
LABEL = "realisation"


def overrides(seed):
    """The scene overrides of realisation ``seed`` (1, 2, ...)."""
    return [f"particles.jitter={JITTER}", f"particles.seed={seed}"]


def is_realisation(label):
    return label.startswith(LABEL)


def by_l0(items):
    """Items (l0, ...) grouped by their first element, the coarsest lattice first:
    [(l0, [item, ...]), ...]."""
    groups = {}
    for item in items:
        groups.setdefault(item[0], []).append(item)
    return sorted(groups.items(), key=lambda g: -g[0])


def spread_cells(errors, tolerance):
    """Table cells of relative errors over realisations: each ("none" where the event never
    happened in that run), the mean and range of the others ("—" without any) and how many lie
    within ``tolerance``."""
    err = np.asarray(errors, float)
    seen = err[np.isfinite(err)]
    each = " / ".join(f"{100 * e:+.1f}%" if np.isfinite(e) else "none" for e in err)
    if not seen.size:
        return [each, "—", "—", f"0 of {len(err)}"]
    return [each, f"{100 * seen.mean():+.1f}%", f"{100 * seen.min():+.1f}% to {100 * seen.max():+.1f}%",
            f"{int((np.abs(seen) <= tolerance).sum())} of {len(err)}"]
