"""The sparse linear algebra of the PPE (device code): the ELL row product and Jacobi-preconditioned CG.

Matrix: K in rank space, its diagonal apart (``diag``) and its off-diagonal entries ELLPACK-stored
slot-major, ``vals[s, r]`` / ``cols[s, r]`` for s < ``row_len[r]``, so that consecutive rows read
consecutive words. :func:`ell_row` is the one row product; ``ell_matvec`` applies it for
``warp.optim.linear.LinearOperator`` and the multigrid cycle reuses it.

CG, three launches per iteration (the count of graph nodes, not the bytes, sets the cost of a solve of
~1e4 rows, where every node is launch-latency bound):

1. ``cg_product``:   q = K p, and per-block partial sums of p.q;
2. ``cg_update``:    alpha = rz / p.q; x += alpha p; r -= alpha q; z = D^-1 r; partial sums of r.z, r.r;
3. ``cg_direction``: beta = rz' / rz; p = z + beta p; the stopping test (r.r <= tol^2 b.b or maxiter).

Each kernel is launched as ``G`` blocks of ``B`` threads that stride over the rows, ``G`` at most
``MAX_BLOCKS``; every block sums the ``G`` partials it needs itself (a strided load and a tile sum), so no
separate reduction launch is needed and every sum is taken in the same order on every run: the solve is
deterministic. Scalars that a kernel reads are written only by an earlier launch (``rz`` is copied
forward by ``cg_product``), so no block reads a value another block of the same launch is writing. On the
CPU (tiles run with one thread per block) a single block walks all rows.

Scalars ``sc``: [0] rz of the current direction, [1] rz of the last update, [2] b.b tol^2 (the absolute
stopping residual squared, as ``warp.optim.linear.cg``'s ``atol_sq``), [3] r.r. ``it_cond``: [0]
iterations done, [1] loop condition for ``wp.capture_while``. Statistics of every solve (this CG's or
Warp's) are accumulated by ``record_one`` in the same two device arrays.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# partial sums per reduction: each block re-sums them (4096 / 256 = 16 loads a thread); fewer blocks leave
# too few rows in flight at 4e6 rows to hide the gathers' latency
MAX_BLOCKS = 4096


@wp.func
def ell_row(cols: wp.array2d(dtype=wp.int32), vals: wp.array2d(dtype=float), row_len: wp.array(dtype=wp.int32),
            diag: wp.array(dtype=float), x: wp.array(dtype=float), r: int):
    """(K x)_r from the stored row r (slot-major ELL, diagonal apart)."""
    acc = diag[r] * x[r]
    for s in range(row_len[r]):
        acc += vals[s, r] * x[cols[s, r]]
    return acc


@wp.kernel
def ell_matvec(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    xin: wp.array(dtype=float),
    y: wp.array(dtype=float),
    z: wp.array(dtype=float),
    alpha: float,
    beta: float,
):
    """z = alpha K x + beta y from the stored rows (Dirichlet rows have no entries and K_ii = 1)."""
    r = wp.tid()
    z[r] = alpha * ell_row(cols, vals, row_len, diag, xin, r) + beta * y[r]


@wp.func
def block_sum(value: float):
    """Sum over the block's threads, returned to every thread (fixed tree order)."""
    return wp.tile_sum(wp.tile(value))[0]


@wp.func
def grid_total(part: wp.array2d(dtype=float), c: int, nblocks: int, lane: int, bd: int):
    """Sum of the ``nblocks`` partials ``part[c, :]`` in the same order in every block."""
    acc = float(0.0)
    k = lane
    while k < nblocks:
        acc += part[c, k]
        k += bd
    return block_sum(acc)


@wp.kernel
def cg_start(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    inv_diag: wp.array(dtype=float),
    b: wp.array(dtype=float),
    x: wp.array(dtype=float),
    n: int,
    nblocks: int,
    r: wp.array(dtype=float),
    z: wp.array(dtype=float),
    p: wp.array(dtype=float),
    part: wp.array2d(dtype=float),
):
    """r = b - K x (the warm start's residual), z = D^-1 r, p = z; partials of b.b, r.r, r.z."""
    blk, lane = wp.tid()
    bd = wp.block_dim()
    bb = float(0.0)
    rr = float(0.0)
    rz = float(0.0)
    row = blk * bd + lane
    while row < n:
        bi = b[row]
        ri = bi - ell_row(cols, vals, row_len, diag, x, row)
        zi = inv_diag[row] * ri
        r[row] = ri
        z[row] = zi
        p[row] = zi
        bb += bi * bi
        rr += ri * ri
        rz += ri * zi
        row += nblocks * bd
    sbb = block_sum(bb)
    srr = block_sum(rr)
    srz = block_sum(rz)
    if lane == 0:
        part[0, blk] = sbb
        part[1, blk] = srr
        part[2, blk] = srz


@wp.kernel
def cg_start_finish(part: wp.array2d(dtype=float), nblocks: int, tol: float, maxiter: int,
                    sc: wp.array(dtype=float), it_cond: wp.array(dtype=wp.int32)):
    """One block: tolerance from |b| (relative, as Warp's cg with atol = 0), first rz, loop condition."""
    blk, lane = wp.tid()
    bd = wp.block_dim()
    bb = grid_total(part, 0, nblocks, lane, bd)
    rr = grid_total(part, 1, nblocks, lane, bd)
    rz = grid_total(part, 2, nblocks, lane, bd)
    if lane == 0:
        atol_sq = tol * tol * bb
        sc[0] = rz
        sc[1] = rz
        sc[2] = atol_sq
        sc[3] = rr
        it_cond[0] = 0
        it_cond[1] = wp.where(maxiter > 0 and rr > atol_sq, 1, 0)


@wp.kernel
def cg_product(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    p: wp.array(dtype=float),
    n: int,
    nblocks: int,
    q: wp.array(dtype=float),
    part: wp.array2d(dtype=float),
    sc: wp.array(dtype=float),
):
    blk, lane = wp.tid()
    bd = wp.block_dim()
    pq = float(0.0)
    row = blk * bd + lane
    while row < n:
        qi = ell_row(cols, vals, row_len, diag, p, row)
        q[row] = qi
        pq += p[row] * qi
        row += nblocks * bd
    s = block_sum(pq)
    if lane == 0:
        part[0, blk] = s
        if blk == 0:
            sc[1] = sc[0]  # rz of this direction, for cg_update/cg_direction (sc[0] is rewritten there)


@wp.kernel
def cg_update(
    inv_diag: wp.array(dtype=float),
    p: wp.array(dtype=float),
    q: wp.array(dtype=float),
    n: int,
    nblocks: int,
    sc: wp.array(dtype=float),
    x: wp.array(dtype=float),
    r: wp.array(dtype=float),
    z: wp.array(dtype=float),
    part: wp.array2d(dtype=float),
):
    blk, lane = wp.tid()
    bd = wp.block_dim()
    pq = grid_total(part, 0, nblocks, lane, bd)
    rz_old = sc[1]
    alpha = float(0.0)
    if pq > 0.0:
        alpha = rz_old / pq
    rz = float(0.0)
    rr = float(0.0)
    row = blk * bd + lane
    while row < n:
        x[row] = x[row] + alpha * p[row]
        ri = r[row] - alpha * q[row]
        zi = inv_diag[row] * ri
        r[row] = ri
        z[row] = zi
        rz += ri * zi
        rr += ri * ri
        row += nblocks * bd
    srz = block_sum(rz)
    srr = block_sum(rr)
    if lane == 0:
        part[1, blk] = srz
        part[2, blk] = srr


@wp.kernel
def cg_direction(
    z: wp.array(dtype=float),
    n: int,
    nblocks: int,
    maxiter: int,
    part: wp.array2d(dtype=float),
    p: wp.array(dtype=float),
    sc: wp.array(dtype=float),
    it_cond: wp.array(dtype=wp.int32),
):
    blk, lane = wp.tid()
    bd = wp.block_dim()
    rz = grid_total(part, 1, nblocks, lane, bd)
    rr = grid_total(part, 2, nblocks, lane, bd)
    rz_old = sc[1]
    beta = float(0.0)
    if rz_old > 0.0:
        beta = rz / rz_old
    row = blk * bd + lane
    while row < n:
        p[row] = z[row] + beta * p[row]
        row += nblocks * bd
    if blk == 0 and lane == 0:
        sc[0] = rz
        sc[3] = rr
        it = it_cond[0] + 1
        it_cond[0] = it
        it_cond[1] = wp.where(it < maxiter and rr > sc[2], 1, 0)


@wp.func
def record_one(it: int, rel: float, converged: bool, stats_i: wp.array(dtype=wp.int32),
               stats_f: wp.array(dtype=float)):
    stats_i[0] = stats_i[0] + 1
    stats_i[1] = stats_i[1] + it
    stats_i[2] = wp.max(stats_i[2], it)
    if not converged:
        stats_i[3] = stats_i[3] + 1
    stats_i[4] = it
    stats_f[0] = wp.max(stats_f[0], rel)
    stats_f[1] = rel


@wp.kernel
def record_cg_device(
    cur_iter: wp.array(dtype=int),
    r_norm_sq: wp.array(dtype=float),
    atol_sq: wp.array(dtype=float),
    tol: float,
    stats_i: wp.array(dtype=wp.int32),
    stats_f: wp.array(dtype=float),
):
    """Accumulate CG statistics without a host read: [steps, iterations, max iterations, unconverged
    steps, last iterations] and [max relative residual, last relative residual]."""
    it = wp.max(cur_iter[0], 0)
    rel = tol * wp.sqrt(r_norm_sq[0] / wp.max(atol_sq[0], 1.0e-38))
    record_one(it, rel, r_norm_sq[0] <= atol_sq[0], stats_i, stats_f)


@wp.kernel
def record_cg_host(
    it: int,
    rel: float,
    converged: int,
    stats_i: wp.array(dtype=wp.int32),
    stats_f: wp.array(dtype=float),
):
    record_one(it, rel, converged != 0, stats_i, stats_f)


@wp.kernel
def cg_record(it_cond: wp.array(dtype=wp.int32), sc: wp.array(dtype=float), tol: float,
              stats_i: wp.array(dtype=wp.int32), stats_f: wp.array(dtype=float)):
    """The statistics of ``record_cg_device`` from this solver's scalars."""
    rel = tol * wp.sqrt(sc[3] / wp.max(sc[2], 1.0e-38))
    record_one(it_cond[0], rel, sc[3] <= sc[2], stats_i, stats_f)
