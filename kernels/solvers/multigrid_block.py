"""Level 1's Galerkin product of ``kernels.solvers.multigrid`` with a block of threads per cell.

Its own module because a tiled launch compiles its module for the launch's block size (Warp keeps a
module variant per block_dim); alone here, no other kernel is compiled for that size.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.solvers.multigrid import CENTER, STENCIL, cell_xyz, offset_slot, vec27

GALERKIN_BLOCK = 32  # threads a cell in galerkin_fine_block (>= 27: one thread writes each stencil slot)


@wp.kernel
def galerkin_fine_block(
    rank_lo: wp.array(dtype=wp.int32),
    rank_hi: wp.array(dtype=wp.int32),
    cell_of_rank: wp.array(dtype=wp.int32),
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    dims: wp.vec3i,
    a: wp.array2d(dtype=float),
    inv_d: wp.array(dtype=float),
):
    """Level 1 = P^T K P: the sum of K's entries over (aggregate of the row, aggregate of the column).

    A block of threads per cell (``wp.launch_tiled``): lane l sums the rows lo + l, lo + l + B, ... of the
    cell (consecutive lanes read consecutive ELL words, where one thread per cell would stride by the ~14
    rows of a cell and walk ~700 entries alone), then a tile reduction adds the lanes' stencils in a fixed
    tree order: deterministic. Where a block is one thread (Warp's CPU) lane 0 sums the rows in order."""
    c, lane = wp.tid()
    nb = wp.block_dim()
    cx = cell_xyz(c, dims)
    acc = vec27()
    r = rank_lo[c] + lane
    hi = rank_hi[c]
    while r < hi:
        if cell_of_rank[r] == c:
            acc[CENTER] = acc[CENTER] + diag[r]
            for k in range(row_len[r]):
                cj = cell_of_rank[cols[k, r]]
                if cj >= 0:
                    oj = cell_xyz(cj, dims)
                    o = offset_slot(oj[0] - cx[0], oj[1] - cx[1], oj[2] - cx[2])
                    acc[o] = acc[o] + vals[k, r]
        r += nb
    tot = wp.tile_reduce(wp.add, wp.tile(acc, preserve_type=True))[0]
    o = lane
    while o < STENCIL:
        a[o, c] = tot[o]
        o += nb
    if lane == 0:
        inv_d[c] = wp.where(tot[CENTER] > 0.0, 1.0 / tot[CENTER], 0.0)
