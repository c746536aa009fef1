"""Connected bodies of fluid in a snapshot: particles linked by chains of pairs closer than
a link length.  Used to tell the bulk of the water from the spray and droplets ahead of it
(the robust surge front).  Plain numpy on the host: a snapshot's positions, no fields."""
import itertools

import numpy as np


def pairs_within(x, r):
    """Index pairs (i, j), i < j, with |x_i - x_j| < r (cell binning, cell = r)."""
    x = np.asarray(x, np.float64)
    n, d = x.shape
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cell = np.floor((x - x.min(0)) / r).astype(np.int64)
    dims = cell.max(0) + 3
    strides = np.cumprod(np.concatenate([[1], dims[:-1]]))
    key = ((cell + 1) * strides).sum(1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    out_i, out_j = [], []
    for off in itertools.product((-1, 0, 1), repeat=d):
        nkey = key + (np.asarray(off) * strides).sum()
        lo = np.searchsorted(skey, nkey, "left")
        hi = np.searchsorted(skey, nkey, "right")
        cnt = hi - lo
        i = np.repeat(np.arange(n), cnt)
        start = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
        j = order[np.arange(len(i)) + start]
        keep = i < j
        i, j = i[keep], j[keep]
        close = ((x[i] - x[j]) ** 2).sum(1) < r * r
        out_i.append(i[close])
        out_j.append(j[close])
    return np.concatenate(out_i), np.concatenate(out_j)


def labels(x, link):
    """Component label of every particle (the smallest index of its body)."""
    n = len(x)
    lab = np.arange(n)
    i, j = pairs_within(x, link)
    while True:
        m = np.minimum(lab[i], lab[j])
        new = lab.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        new = new[new]  # pointer jumping: halves the remaining chain lengths
        if np.array_equal(new, lab):
            return lab
        lab = new


def largest_body(x, link):
    """Boolean mask of the particles of the largest connected body."""
    if len(x) == 0:
        return np.zeros(0, bool)
    lab = labels(x, link)
    ids, counts = np.unique(lab, return_counts=True)
    return lab == ids[np.argmax(counts)]
