"""What a simulation allocates, before it allocates it: the memory guard's model.

The sizes follow the allocation rules of :class:`~.simulation.Simulation` (which takes its
neighbour-list and coarse-band capacities from here), field by field:

* per particle: the state, the list's and the PPE's per-row arrays, the step's work
  vectors, the PCG vectors, the undo copy, shifting and collision -- ``a_d`` reals and
  ``PER_PARTICLE_INTS`` bytes of integers (``a_2 = 29``, ``a_3 = 39``: counted from the
  fields a 2D and a 3D dam break allocate, f64 and f32, ``tests/test_memory.py``);
* per neighbour-list entry: the neighbour index (i32); the list holds ``reserve x`` the ideal
  lattice's count; its inner section (the smaller radii plus the skin) an index per entry,
  with the same reserve, and a count and a start per particle;
* with ``numerics.pair_weights``, the PPE's pair store: a column (i32) and a weight (a real)
  per pair of unknowns within the Laplacian radius, room for ``PAIR_RESERVE x`` the ideal
  lattice's count around every fluid and wall particle, and a count and a start per particle;
* per grid cell: the cell counts and starts (i32);
* the two-level preconditioner: its band (a real per entry), a cell map and a work vector;
  the band holds ``n_coarse (bw + 1)`` entries (:mod:`taichi_mps.linalg.twolevel`), with the
  occupied cells ``n_coarse`` taken as twice the cells the particles would fill packed
  (a flow half fills the cells it reaches) and the bandwidth ``bw`` bounded by the grid's
  narrow directions (a row in 2D, a plane in 3D);
* with loads booked (named solids): the reaction's impulse and step vectors, each fluid
  particle's force matrix M_i (``2 d + d^2`` reals a particle);
* on the host: the built particle arrays and one snapshot copy (``to_numpy``) of them, and
  the runtime's own ``RUNTIME_BYTES`` (compiled kernels, allocator pools; measured: 55-60 MB
  at any size on the CPU backend).

A list or band that must grow during the run (a crowd denser than the reserve) is checked
again when it grows (:func:`check_growth`).
"""
import math

from .. import backend
from ..mps.weights import lattice_constants

# reals per particle in the simulation's fields (2D, 3D) and bytes of integer fields
REALS_PER_PARTICLE = {2: 29, 3: 39}
PER_PARTICLE_INTS = 40
GRID_BYTES_PER_CELL = 12
# neighbour-list room over the ideal lattice's count (denser in 2D, where it is cheap)
LIST_RESERVE = {2: 2.0, 3: 1.5}
PAIR_RESERVE = 1.25
# host arrays per particle: the built x, v, kind and a snapshot's x, v, p, n, kind (f64)
HOST_REALS_PER_PARTICLE = {2: 16, 3: 20}
RUNTIME_BYTES = 64 * 2**20
MARGIN = 1.15


class MemoryShort(RuntimeError):
    """An allocation the run needs would not fit in the memory left (names what and how much)."""


def list_entries(capacity: int, dim: int, l0: float, radius: float) -> int:
    """Entries of the neighbour list made for ``capacity`` particles of spacing ``l0``."""
    ideal = lattice_constants(dim, l0, radius).count
    return int(capacity * ideal * LIST_RESERVE[dim]) + 64


def initial_band(capacity: int) -> int:
    """The two-level preconditioner's first band storage (grown on demand)."""
    return max(4096, 16 * capacity)


def real_bytes(precision: str) -> int:
    return 8 if precision == "f64" else 4


def list_bytes(entries: int) -> int:
    """The neighbour list of ``entries`` entries."""
    return 4 * entries


def pair_entries(unknowns: int, dim: int, l0: float, re_lap: float) -> int:
    """The PPE pair store's first room for ``unknowns`` fluid and wall particles: 1.25x the
    ideal lattice's count each (wall rows hold half a neighbourhood and surface rows none:
    shipped dam breaks and a sloshing tank measured 0.46-0.78 of the count; grown on demand)."""
    return int(PAIR_RESERVE * unknowns * lattice_constants(dim, l0, re_lap).count) + 64


def pair_bytes(entries: int, precision: str) -> int:
    """The PPE pair store of ``entries`` entries (a column and a weight each)."""
    return entries * (4 + real_bytes(precision))


def band_bytes(entries: int, capacity: int, cells: int, precision: str) -> int:
    """The two-level preconditioner: its band, its cell map and numbering, its work vector."""
    return entries * real_bytes(precision) + 8 * cells + capacity * (real_bytes(precision) + 4)


def band_estimate(n: int, dim: int, params, grid_shape) -> int:
    """Band entries the two-level preconditioner will need for ``n`` particles on a grid of
    ``grid_shape`` cells (see the module's docstring)."""
    side = params.re_max + params.skin
    n_coarse = min(math.prod(grid_shape), int(2 * n / (side / params.l0) ** dim) + 1)
    narrow = sorted(grid_shape)
    # the stride of the longest axis, plus the diagonal neighbours' offsets below it
    bw = math.prod(narrow[:dim - 1]) + (narrow[0] if dim == 3 else 0) + 1
    return max(initial_band(n), n_coarse * (bw + 1))


def estimate_bytes(n: int, dim: int, params, precision: str, grid_shape, preconditioner: str,
                   loads: bool = False) -> int:
    """Bytes a run of ``n`` particles on a grid of ``grid_shape`` cells needs: fields (the
    two-level band as the flow will need it; the pair store as if every particle were an
    unknown) and host copies, with a 15% margin (``preconditioner``: the one the run
    resolves; ``loads``: it books loads)."""
    cells = math.prod(grid_shape)
    fields = field_bytes(n, dim, params, precision, cells, preconditioner, loads)
    if preconditioner == "twolevel":
        fields += (band_estimate(n, dim, params, grid_shape) - initial_band(n)) * real_bytes(precision)
    return int(MARGIN * (fields + n * HOST_REALS_PER_PARTICLE[dim] * 8 + RUNTIME_BYTES))


def field_bytes(n: int, dim: int, params, precision: str, cells: int, preconditioner: str,
                loads: bool = False, unknowns: int = None) -> int:
    """Bytes of the Taichi fields a simulation of ``n`` particles (``unknowns`` of them fluid
    and wall, default all) allocates at its start."""
    r = real_bytes(precision)
    fields = n * (REALS_PER_PARTICLE[dim] * r + PER_PARTICLE_INTS)
    if loads:
        fields += n * (2 * dim + dim * dim) * r
    fields += list_bytes(list_entries(n, dim, params.l0, params.re_max + params.skin))
    if params.pair_weights:
        fields += pair_bytes(pair_entries(n if unknowns is None else unknowns, dim, params.l0, params.re_lap),
                             precision) + 8 * n
    if params.re_inner:   # the list's inner section (Simulation)
        fields += 4 * list_entries(n, dim, params.l0, params.re_inner + params.skin) + 8 * n
    fields += GRID_BYTES_PER_CELL * cells
    if preconditioner == "twolevel":
        fields += band_bytes(initial_band(n), n, cells, precision)
    return int(fields)


def check_growth(what: str, new_bytes: int):
    """Refuse to grow ``what`` by ``new_bytes`` when that would not fit in the memory left."""
    avail = backend.available_memory()
    if avail is not None and new_bytes > 0.9 * avail:
        raise MemoryShort(f"out of memory: the {what} must grow by {new_bytes / 2**30:.2f} GiB and "
                          f"{avail / 2**30:.2f} GiB is available; use a coarser particles.l0, or "
                          f"numerics.pair_weights = false")
