"""Jacobi-preconditioned conjugate gradients on the ranked ELL matrix of ``ppe``, three launches per iteration.

Warp's ``warp.optim.linear.cg`` runs each iteration as ~10 graph nodes (the product, a tiled dot and its
sum round, the x/r update, the preconditioner, a second dot and sum round, the direction update, the
stopping test). On the seed ground-collapse scene's 13k rows every node is launch-latency bound
(~45 us per iteration, bench/NOTES.md), so the count of nodes, not the bytes, sets the cost. Here:

1. ``cg_product``:   q = K p, and per-block partial sums of p.q;
2. ``cg_update``:    alpha = rz / p.q; x += alpha p; r -= alpha q; z = D^-1 r; partial sums of r.z, r.r;
3. ``cg_direction``: beta = rz' / rz; p = z + beta p; the stopping test (r.r <= tol^2 b.b or maxiter).

Each kernel is launched as ``G`` blocks of ``B`` threads that stride over the rows, ``G`` at most
``MAX_BLOCKS``; every block sums the ``G`` partials it needs itself (a strided load and a tile sum), so no
separate reduction launch is needed and every sum is taken in the same order on every run: the solve is
deterministic, as Warp's tiled dots are. Scalars that a kernel reads are written only by an earlier
launch (``rz`` is copied forward by ``cg_product``), so no block reads a value another block of the same
launch is writing. On the CPU (tiles run with one thread per block) a single block walks all rows.

Scalars ``sc``: [0] rz of the current direction, [1] rz of the last update, [2] b.b tol^2 (the absolute
stopping residual squared, as Warp's ``atol_sq``), [3] r.r, [4:8] the Chronopoulos-Gear alpha, gamma
(read, written). ``it_cond``: [0] iterations done, [1] loop condition for ``wp.capture_while``, [2] the
iteration count as ``cgcg_update`` reads it.

Two launches per iteration (``method="cgcg"``): the Chronopoulos & Gear (1989, J. Comput. Appl. Math. 25,
153-168) form of the same preconditioned CG, which takes both inner products of an iteration (r.u and
K u . u) in one pass and carries s = K p by the recurrence s = K u + beta s, so the vector update and the
product are the only two passes: ``cgcg_update`` (alpha and beta from the partials, the stopping test, p,
s, x, r, u) and ``cgcg_product`` (w = K u and the partials). The recurrence costs some round-off against
the standard form (Ghysels & Vanroose 2014 discuss its attainable accuracy); tests/test_isph.py checks it
against Warp's CG.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.solvers.isph.ppe import ell_row

from warp_sphdem.kernels.solvers.isph.ppe import record_one

# partial sums per reduction: each block re-sums them (4096 / 256 = 16 loads a thread); at 1024 the 4e6-row
# product ran 11 % slower than one thread per row (too few rows in flight to hide the gathers' latency)
MAX_BLOCKS = 4096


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


@wp.kernel
def cgcg_product(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    u: wp.array(dtype=float),
    r: wp.array(dtype=float),
    n: int,
    nblocks: int,
    w: wp.array(dtype=float),
    part: wp.array2d(dtype=float),
    sc: wp.array(dtype=float),
    it_cond: wp.array(dtype=wp.int32),
):
    """Chronopoulos-Gear: w = K u and partials of gamma = r.u, delta = w.u, r.r in one pass; block 0 moves
    this iteration's (alpha, gamma) and the iteration count to the slots the next ``cgcg_update`` reads
    (that kernel's block 0 rewrites the originals while its other blocks read)."""
    blk, lane = wp.tid()
    bd = wp.block_dim()
    g = float(0.0)
    dl = float(0.0)
    rr = float(0.0)
    row = blk * bd + lane
    while row < n:
        ui = u[row]
        ri = r[row]
        wi = ell_row(cols, vals, row_len, diag, u, row)
        w[row] = wi
        g += ri * ui
        dl += wi * ui
        rr += ri * ri
        row += nblocks * bd
    sg = block_sum(g)
    sd = block_sum(dl)
    sr = block_sum(rr)
    if lane == 0:
        part[0, blk] = sg
        part[1, blk] = sd
        part[2, blk] = sr
        if blk == 0:
            sc[4] = sc[6]
            sc[5] = sc[7]
            it_cond[2] = it_cond[0]


@wp.kernel
def cgcg_update(
    inv_diag: wp.array(dtype=float),
    w: wp.array(dtype=float),
    n: int,
    nblocks: int,
    maxiter: int,
    part: wp.array2d(dtype=float),
    sc: wp.array(dtype=float),
    it_cond: wp.array(dtype=wp.int32),
    p: wp.array(dtype=float),
    s: wp.array(dtype=float),
    x: wp.array(dtype=float),
    r: wp.array(dtype=float),
    u: wp.array(dtype=float),
):
    """Chronopoulos-Gear: the stopping test on r.r, then beta = gamma / gamma_old, alpha = gamma /
    (delta - beta gamma / alpha_old), p = u + beta p, s = w + beta s (= K p by recurrence), x += alpha p,
    r -= alpha s, u = D^-1 r. A converged test leaves every vector as it is."""
    blk, lane = wp.tid()
    bd = wp.block_dim()
    g = grid_total(part, 0, nblocks, lane, bd)
    dl = grid_total(part, 1, nblocks, lane, bd)
    rr = grid_total(part, 2, nblocks, lane, bd)
    it = it_cond[2]
    go = rr > sc[2] and it < maxiter
    alpha = float(0.0)
    beta = float(0.0)
    if it == 0:
        if dl > 0.0:
            alpha = g / dl
    else:
        a_old = sc[4]
        g_old = sc[5]
        if g_old > 0.0:
            beta = g / g_old
        den = dl - beta * g / wp.where(a_old != 0.0, a_old, 1.0)
        if den > 0.0:
            alpha = g / den
    if go:
        row = blk * bd + lane
        while row < n:
            pi = u[row] + beta * p[row]
            si = w[row] + beta * s[row]
            p[row] = pi
            s[row] = si
            x[row] = x[row] + alpha * pi
            ri = r[row] - alpha * si
            r[row] = ri
            u[row] = inv_diag[row] * ri
            row += nblocks * bd
    if blk == 0 and lane == 0:
        sc[3] = rr
        if go:
            sc[6] = alpha
            sc[7] = g
            it_cond[0] = it + 1
        it_cond[1] = wp.where(go, 1, 0)


@wp.kernel
def cgcg_residual(part: wp.array2d(dtype=float), nblocks: int, sc: wp.array(dtype=float)):
    """One block: r.r after the last update (the last ``cgcg_product``'s partials) for the statistics."""
    blk, lane = wp.tid()
    rr = grid_total(part, 2, nblocks, lane, wp.block_dim())
    if lane == 0:
        sc[3] = rr


@wp.kernel
def cg_record(it_cond: wp.array(dtype=wp.int32), sc: wp.array(dtype=float), tol: float,
              stats_i: wp.array(dtype=wp.int32), stats_f: wp.array(dtype=float)):
    """The statistics of ``ppe.record_cg_device`` from this solver's scalars."""
    rel = tol * wp.sqrt(sc[3] / wp.max(sc[2], 1.0e-38))
    record_one(it_cond[0], rel, sc[3] <= sc[2], stats_i, stats_f)


# ---- one launch per solve ----------------------------------------------------------------------------
# The three launches of an iteration above cost ~11 us each on the seed scene's 13k rows (bench/NOTES.md):
# latency, not bytes. ``cg_persistent`` runs the whole solve in one launch of at most one block per SM, so
# that every block is resident at once, and replaces the launch boundaries by a grid barrier. The direction
# update is folded into the product (q = K (z + beta p_old), each block writing its own rows of the new p
# into the other half of the ping-pong buffer ``p2``), which leaves two barriers per iteration.

_GRID_BARRIER = """
#if defined(__CUDA_ARCH__)
    __syncthreads();
    if (nblocks > 1 && lane == 0) {
        volatile int* vb = (volatile int*)bar.data;
        const int gen = vb[1];
        __threadfence();
        if (atomicAdd((int*)bar.data, 1) == nblocks - 1) {
            vb[0] = 0;
            __threadfence();
            atomicAdd((int*)bar.data + 1, 1);
        } else {
            while (vb[1] == gen) {}
        }
        __threadfence();
    }
    __syncthreads();
#endif
"""


@wp.func_native(_GRID_BARRIER)
def grid_barrier(bar: wp.array(dtype=wp.int32), nblocks: int, lane: int):
    """Every thread of every block waits here until all ``nblocks`` blocks have arrived; writes made before
    are visible after (the fence / atomic-counter / generation pattern of cooperative groups' grid sync).
    ``bar`` = [arrivals, generation], arrivals 0 between barriers. Only valid when all blocks are resident
    at once (the launch's block count at most the SM count). A no-op on the CPU, where one block runs."""
    ...


@wp.func
def ell_row_direction(cols: wp.array2d(dtype=wp.int32), vals: wp.array2d(dtype=float),
                      row_len: wp.array(dtype=wp.int32), diag: wp.array(dtype=float), z: wp.array(dtype=float),
                      p2: wp.array2d(dtype=float), cur: int, beta: float, r: int):
    """(K p)_r for the new direction p = z + beta p2[cur] formed on the fly (the same float ops as
    ``cg_direction`` then ``ell_row``)."""
    acc = diag[r] * (z[r] + beta * p2[cur, r])
    for s in range(row_len[r]):
        c = cols[s, r]
        acc += vals[s, r] * (z[c] + beta * p2[cur, c])
    return acc


@wp.kernel
def cg_persistent(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    inv_diag: wp.array(dtype=float),
    b: wp.array(dtype=float),
    x: wp.array(dtype=float),
    n: int,
    nblocks: int,
    tol: float,
    maxiter: int,
    r: wp.array(dtype=float),
    z: wp.array(dtype=float),
    p2: wp.array2d(dtype=float),
    q: wp.array(dtype=float),
    part: wp.array2d(dtype=float),
    bar: wp.array(dtype=wp.int32),
    sc: wp.array(dtype=float),
    it_cond: wp.array(dtype=wp.int32),
):
    """The whole Jacobi-CG of ``cg_start`` .. ``cg_direction`` (same stopping rule, same scalars out) in
    one launch. Partials: [0..2] b.b, r.r, r.z of the start, [3] p.q, [1..2] r.z, r.r of each update; each
    slot is rewritten only after a barrier that every reader of its last value has passed."""
    blk, lane = wp.tid()
    bd = wp.block_dim()
    stride = nblocks * bd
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
        p2[0, row] = 0.0  # the first direction is z itself (beta = 0)
        bb += bi * bi
        rr += ri * ri
        rz += ri * zi
        row += stride
    sbb = block_sum(bb)
    srr = block_sum(rr)
    srz = block_sum(rz)
    if lane == 0:
        part[0, blk] = sbb
        part[1, blk] = srr
        part[2, blk] = srz
    grid_barrier(bar, nblocks, lane)
    bb = grid_total(part, 0, nblocks, lane, bd)
    rr = grid_total(part, 1, nblocks, lane, bd)
    rz = grid_total(part, 2, nblocks, lane, bd)
    atol_sq = tol * tol * bb
    beta = float(0.0)
    cur = int(0)
    it = int(0)
    while it < maxiter and rr > atol_sq:
        nxt = 1 - cur
        pq = float(0.0)
        row = blk * bd + lane
        while row < n:
            qi = ell_row_direction(cols, vals, row_len, diag, z, p2, cur, beta, row)
            pn = z[row] + beta * p2[cur, row]
            p2[nxt, row] = pn
            q[row] = qi
            pq += pn * qi
            row += stride
        spq = block_sum(pq)
        if lane == 0:
            part[3, blk] = spq
        grid_barrier(bar, nblocks, lane)
        pq = grid_total(part, 3, nblocks, lane, bd)
        alpha = float(0.0)
        if pq > 0.0:
            alpha = rz / pq
        rzp = float(0.0)
        rrp = float(0.0)
        row = blk * bd + lane
        while row < n:
            x[row] = x[row] + alpha * p2[nxt, row]
            ri = r[row] - alpha * q[row]
            zi = inv_diag[row] * ri
            r[row] = ri
            z[row] = zi
            rzp += ri * zi
            rrp += ri * ri
            row += stride
        srz = block_sum(rzp)
        srr = block_sum(rrp)
        if lane == 0:
            part[1, blk] = srz
            part[2, blk] = srr
        grid_barrier(bar, nblocks, lane)
        rz_new = grid_total(part, 1, nblocks, lane, bd)
        rr = grid_total(part, 2, nblocks, lane, bd)
        beta = float(0.0)
        if rz > 0.0:
            beta = rz_new / rz
        rz = rz_new
        cur = nxt
        it += 1
    if blk == 0 and lane == 0:
        sc[0] = rz
        sc[1] = rz
        sc[2] = atol_sq
        sc[3] = rr
        it_cond[0] = it
        it_cond[1] = 0
