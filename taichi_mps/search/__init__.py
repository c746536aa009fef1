"""Neighbour search: the prefix scan, the counting-sort neighbour grid and the Verlet list.

Both structures serve one contract, ``for_each_neighbour(i, xi, re, mask, body, acc)``."""
