"""Neighbour grid: a uniform grid of cells built by sorting particles by cell (device code).

The grid is dense over a bounding box; cell coordinates are clamped to it, so particles outside the box
land in border cells. Clamping is monotone and 1-Lipschitz in cell units, so two points closer than one
cell size still sit in the same or adjacent cells and the 27-cell walk stays exact. The host caps the cell
count (memory stays bounded for a huge domain with few particles) by enlarging cells, which keeps the walk
exact and only adds candidates. Retired particles (``active[i] == 0``) get the key ``cell_count`` and sort
past every cell: no walk sees them.

Cell ranges come from a histogram and an exclusive scan, so every cell, empty or not, has
``cell_start[c] <= cell_end[c] == cell_start[c + 1]``: the three x-adjacent cells of a row form one
contiguous range of sorted slots, and a walk over the 27 cells around a point reads 9 row ranges. The walk
is written once, as a query in the style of Warp's ``hash_grid_query``, and every kernel that walks the
cells around a point (here, in the solvers, the coupling and the supply) goes through it::

    q = grid_query(grid, x)
    while True:
        q = grid_query_next(grid, q)
        j = q.index  # a candidate: the caller filters by distance
        if j < 0:
            break
        ...

It visits rows in (dz, dy) order, each row's slots in sorted order: the order of a per-cell walk in
(dz, dy, dx, slot), so every sum over the walk is formed in the same order on every device. The advance
comes first in the loop body, so ``continue`` is safe there. A Warp function receives its struct argument
by value, hence the query is returned rather than advanced in place.
"""

import warp as wp

# max_unroll 1: the neighbour walks stay loops instead of one copy of the pair body per cell (fewer
# registers and spills on the GPU, a third of the CPU compile time, the same operations in the same order)
wp.set_module_options({"max_unroll": 1})


@wp.struct
class Grid:
    lo: wp.vec3  # m, lower corner of the gridded box
    inv_cell: float  # 1/m
    dims: wp.vec3i
    cell_start: wp.array(dtype=wp.int32)  # first sorted slot of each cell
    cell_end: wp.array(dtype=wp.int32)  # one past the last
    sorted_ids: wp.array(dtype=wp.int32)  # particle index at each sorted slot


@wp.func
def grid_cell(grid: Grid, x: wp.vec3):
    q = (x - grid.lo) * grid.inv_cell
    cx = wp.clamp(int(wp.floor(q[0])), 0, grid.dims[0] - 1)
    cy = wp.clamp(int(wp.floor(q[1])), 0, grid.dims[1] - 1)
    cz = wp.clamp(int(wp.floor(q[2])), 0, grid.dims[2] - 1)
    return wp.vec3i(cx, cy, cz)


@wp.func
def grid_row_range(grid: Grid, c: wp.vec3i, dy: int, dz: int):
    """Sorted-slot range [start, end) of cells (c.x-1 .. c.x+1, c.y+dy, c.z+dz), clipped to the grid: the
    row step of :func:`grid_query_next`, which every walk goes through."""
    y = c[1] + dy
    z = c[2] + dz
    if y < 0 or z < 0 or y >= grid.dims[1] or z >= grid.dims[2]:
        return wp.vec2i(0, 0)
    row = (z * grid.dims[1] + y) * grid.dims[0]
    x0 = wp.max(c[0] - 1, 0)
    x1 = wp.min(c[0] + 1, grid.dims[0] - 1)
    return wp.vec2i(grid.cell_start[row + x0], grid.cell_end[row + x1])


@wp.struct
class GridQuery:
    """State of a walk over the particles of the 27 cells around a point (:func:`grid_query`)."""
    cell: wp.vec3i  # the point's cell
    row: int  # rows begun, 0..9; row r is (dz, dy) = (r // 3 - 1, r % 3 - 1)
    slot: int  # next sorted slot of the current row
    end: int  # one past the current row's last slot
    index: int  # particle of the slot visited last, -1 once the walk is over


@wp.func
def grid_query(grid: Grid, x: wp.vec3):
    """A walk over every particle in the 27 cells around ``x`` (a superset of those within one cell
    size of ``x``); advance it with :func:`grid_query_next`."""
    q = GridQuery()
    q.cell = grid_cell(grid, x)
    q.row = 0
    q.slot = 0
    q.end = 0
    q.index = -1
    return q


@wp.func
def grid_query_next(grid: Grid, q: GridQuery):
    """The walk ``q`` advanced by one particle: its ``index`` is the next candidate, or -1 at the end."""
    r = q
    if r.slot < r.end:  # within a row: the common case first, which compiles to the tighter loop
        r.index = grid.sorted_ids[r.slot]
        r.slot += 1
        return r
    while r.slot >= r.end and r.row < 9:
        rng = grid_row_range(grid, r.cell, r.row % 3 - 1, r.row // 3 - 1)
        r.slot = rng[0]
        r.end = rng[1]
        r.row += 1
    if r.slot < r.end:
        r.index = grid.sorted_ids[r.slot]
        r.slot += 1
    else:
        r.index = -1
    return r


@wp.kernel
def assign_cells(
    grid: Grid,
    x: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    cell_count: int,
    keys: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    key = cell_count
    if active[i] != 0:
        c = grid_cell(grid, x[i])
        key = (c[2] * grid.dims[1] + c[1]) * grid.dims[0] + c[0]
    keys[i] = key
    values[i] = i


@wp.kernel
def cell_histogram(keys: wp.array(dtype=wp.int32), cell_count: int, counts: wp.array(dtype=wp.int32)):
    key = keys[wp.tid()]
    if key < cell_count:
        wp.atomic_add(counts, key, 1)


@wp.kernel
def cell_ends(cell_start: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
              cell_end: wp.array(dtype=wp.int32)):
    c = wp.tid()
    cell_end[c] = cell_start[c] + counts[c]


@wp.kernel
def count_neighbors(
    grid: Grid,
    x: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    radius: float,
    counts: wp.array(dtype=wp.int32),
):
    """Neighbours of each particle within ``radius`` (itself excluded); walks particles in cell order."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if active[i] == 0:
        counts[i] = 0
        return
    xi = x[i]
    r2 = radius * radius
    n = int(0)
    q = grid_query(grid, xi)
    while True:
        q = grid_query_next(grid, q)
        j = q.index
        if j < 0:
            break
        if j != i:
            d = x[j] - xi
            if wp.dot(d, d) <= r2:
                n += 1
    counts[i] = n


@wp.struct
class NeighborList:
    """Per-step neighbour list of the rows of one particle set (the ISPH water, in rank = cell order):
    ``nbr[k, row]`` (slot-major, so that consecutive rows read consecutive words) holds the k-th particle
    within the radius, ``count[row]`` how many (the row's own particle included), ``row_of_slot[slot]``
    the row of the particle at each sorted slot of the grid it was built from. The sweeps that walk it do
    not test the distance again: the build made the same float32 test on the same positions."""
    nbr: wp.array2d(dtype=wp.int32)
    count: wp.array(dtype=wp.int32)
    row_of_slot: wp.array(dtype=wp.int32)


@wp.kernel
def build_neighbor_list(
    grid: Grid,
    x: wp.array(dtype=wp.vec3),
    n_rows: int,
    radius: float,
    nl: NeighborList,
    warn_count: int,
    overflow: wp.array(dtype=wp.int32),
):
    """Every particle j with |x_i - x_j| < ``radius`` (strict, itself included) for each particle
    i < ``n_rows``, in the order of the grid walk: a sweep over the list visits the pairs in the order a
    grid walk would, so its sums are the same bitwise. Overflow: the count is capped at the capacity and
    ``overflow[0]`` = 1 (read by the solver's check); ``overflow[1]`` the largest count from ``warn_count``
    up, over every build (the run's near-capacity warning)."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i >= n_rows:
        return
    row = nl.row_of_slot[slot]
    cap = nl.nbr.shape[0]
    xi = x[i]
    r2max = radius * radius
    n = int(0)
    q = grid_query(grid, xi)
    while True:
        q = grid_query_next(grid, q)
        j = q.index
        if j < 0:
            break
        d = xi - x[j]
        if wp.dot(d, d) < r2max:
            if n < cap:
                nl.nbr[n, row] = j
            n += 1
    if n >= warn_count:
        wp.atomic_max(overflow, 1, n)
    if n > cap:
        wp.atomic_max(overflow, 0, 1)
        n = cap
    nl.count[row] = n
