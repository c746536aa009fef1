"""Exclusive prefix sum of an i32 field, in two levels, on every backend.

Taichi's ``PrefixSumExecutor`` runs only on CUDA/Vulkan.  Here: blocks of ``BLOCK``
entries are scanned serially in parallel over blocks, the block totals are scanned
serially, and the offsets are added back in parallel.
"""
import taichi as ti

BLOCK = 256


@ti.func
def exclusive_scan(counts: ti.template(), starts: ti.template(), block_sum: ti.template(), n,
                   serial: ti.template() = False):
    """starts[k] = sum(counts[:k]) for k <= n; must be called at the top level of a kernel
    (it issues three offloaded loops).  ``block_sum`` needs ceil(n/BLOCK) entries.  With
    ``serial`` every loop runs serially (the CPU: a task dispatch costs more than the sums)."""
    nb = (n + BLOCK - 1) // BLOCK
    ti.loop_config(serialize=serial)
    for b in range(nb):
        s = 0
        for c in range(b * BLOCK, ti.min((b + 1) * BLOCK, n)):
            starts[c] = s
            s += counts[c]
        block_sum[b] = s
    ti.loop_config(serialize=True)
    for b in range(nb):
        if b > 0:
            block_sum[b] += block_sum[b - 1]
    ti.loop_config(serialize=serial)
    for c in range(n):
        b = c // BLOCK
        if b > 0:
            starts[c] += block_sum[b - 1]
    starts[n] = block_sum[nb - 1] if nb > 0 else 0
