"""n0 and lambda against an independent brute-force sum over integer lattice offsets."""
import itertools
import math

import pytest

from taichi_mps.mps.weights import lattice_constants


def brute(dim, l0, re):
    k = int(re / l0) + 2
    n0 = lam_num = 0.0
    count = 0
    for off in itertools.product(range(-k, k + 1), repeat=dim):
        r = l0 * math.sqrt(sum(o * o for o in off))
        if 0 < r < re:
            w = re / r - 1
            n0 += w
            lam_num += r * r * w
            count += 1
    return n0, lam_num / n0, count


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("ratio", [2.1, 3.1, 4.0])
@pytest.mark.parametrize("l0", [0.33, 0.01])
def test_lattice_constants(dim, ratio, l0):
    lc = lattice_constants(dim, l0, ratio * l0)
    n0, lam, count = brute(dim, l0, ratio * l0)
    assert lc.n0 == pytest.approx(n0, rel=1e-12)
    assert lc.lam == pytest.approx(lam, rel=1e-12)
    assert lc.count == count


def test_known_values():
    # 2D, re = 2.1 l0: 4 at l0, 4 at sqrt2 l0, 4 at 2 l0 -> 12 neighbours
    lc = lattice_constants(2, 1.0, 2.1)
    assert lc.count == 12
    assert lc.n0 == pytest.approx(4 * (2.1 - 1) + 4 * (2.1 / math.sqrt(2) - 1) + 4 * (2.1 / 2 - 1))
    assert lattice_constants(3, 1.0, 2.1).count == 32  # 6 + 12 + 8 + 6
