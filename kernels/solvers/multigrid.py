"""Aggregation multigrid cycle for the ranked PPE: the device side of ``warp_sphdem.solvers.multigrid``.

Levels. Level 0 is the PPE itself, K in rank space (the ELL matrix of ``kernels.solvers.pcg``). Level 1
aggregates the water particles by the cell of the ISPH neighbour grid they sit in (cell = the 2.4 d
influence radius, ~14 particles a cell); level l + 1 aggregates 2 x 2 x 2 cells of level l.
Prolongation P is piecewise constant (unsmoothed aggregation) and every coarse operator the Galerkin
product P^T K P, so each coarse level is a 27-point stencil on a regular grid of cells (neighbours of a
particle lie within one cell, and 2 x 2 x 2 grouping keeps stencil offsets in {-1, 0, 1}^3). It is stored
slot-major ``A[o, cell]`` with o = 9 (dz + 1) + 3 (dy + 1) + (dx + 1), empty cells being zero rows that
the smoother skips (inverse diagonal 0). Cells number as the neighbour grid's, x fastest.

Cycle (Vanek, Mandel & Brezina 1996, Computing 56:179, unsmoothed variant; Notay 2010, ETNA 37:123 on
aggregation with CG): one damped-Jacobi pre-smoothing step from zero (x = w D^-1 r), the residual
restricted by summing over each aggregate, the coarse correction scaled by ``scale`` (the over-correction
of Braess 1995, Computing 55:379, that plain aggregation needs: the Galerkin operator of a
piecewise-constant prolongation is about twice too stiff for the smooth error), one damped-Jacobi
post-smoothing step, and a few Jacobi sweeps on the coarsest grid. Pre- and post-smoother are the same
symmetric operator and the coarsest solve is a fixed polynomial in its matrix, so the cycle is a
symmetric linear operator: a valid CG preconditioner.

On the fine level the products with K are :func:`~warp_sphdem.kernels.solvers.pcg.ell_row`; on the coarse
levels restriction is folded into the kernel that computes its children's residuals, and prolongation
into the post-smoothing step (the prolonged guess of a neighbour is computed where it is read). Every
sum runs in one fixed order: the cycle is deterministic.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.solvers.pcg import ell_row

STENCIL = 27
CENTER = 13

vec27 = wp.types.vector(length=STENCIL, dtype=wp.float32)


@wp.func
def cell_xyz(c: int, dims: wp.vec3i):
    t = c // dims[0]
    return wp.vec3i(c - t * dims[0], t - (t // dims[1]) * dims[1], t // dims[1])


@wp.func
def cell_id(dims: wp.vec3i, x: int, y: int, z: int):
    """Linear id of cell (x, y, z), -1 outside the grid."""
    if x < 0 or y < 0 or z < 0 or x >= dims[0] or y >= dims[1] or z >= dims[2]:
        return -1
    return (z * dims[1] + y) * dims[0] + x


@wp.func
def offset_slot(dx: int, dy: int, dz: int):
    return 9 * (dz + 1) + 3 * (dy + 1) + (dx + 1)


@wp.func
def stencil_neighbor(dims: wp.vec3i, p: wp.vec3i, o: int):
    """Cell at stencil slot o of cell p (the inverse of ``offset_slot``), -1 outside the grid."""
    return cell_id(dims, p[0] + (o % 3) - 1, p[1] + ((o // 3) % 3) - 1, p[2] + (o // 9) - 1)


# ---- set-up, every step after the PPE is assembled ------------------------------------------------------

@wp.kernel
def cell_rank_ranges(
    cell_start: wp.array(dtype=wp.int32),
    cell_end: wp.array(dtype=wp.int32),
    slot_flag: wp.array(dtype=wp.int32),
    slot_rank: wp.array(dtype=wp.int32),
    perm: wp.array(dtype=wp.int32),
    dirichlet: wp.array(dtype=wp.int32),
    rank_lo: wp.array(dtype=wp.int32),
    rank_hi: wp.array(dtype=wp.int32),
    cell_of_rank: wp.array(dtype=wp.int32),
):
    """Ranks [lo, hi) of the water particles in each grid cell (ranks number water in sorted-slot order,
    so a cell's are contiguous) and the inverse map rank -> cell. Dirichlet rows (free surface, pinned;
    identity rows with no column coupling) belong to no aggregate, -1: K is block diagonal between them
    and the rest, the cycle then acts on them as a diagonal scaling and keeps P = 0 there exactly (a zero
    residual stays a zero correction). Ranks outside every cell (retired particles, sorted past the last
    cell) keep the -1 the host filled in."""
    c = wp.tid()
    s0 = cell_start[c]
    s1 = cell_end[c]
    lo = int(0)
    hi = int(0)
    if s1 > s0:
        lo = slot_rank[s0]
        hi = slot_rank[s1 - 1] + slot_flag[s1 - 1]
    rank_lo[c] = lo
    rank_hi[c] = hi
    for r in range(lo, hi):
        if dirichlet[perm[r]] == 0:
            cell_of_rank[r] = c


@wp.kernel
def galerkin_coarsen(
    a_f: wp.array2d(dtype=float),
    dims_f: wp.vec3i,
    dims_c: wp.vec3i,
    a_c: wp.array2d(dtype=float),
    inv_d_c: wp.array(dtype=float),
):
    """Level l + 1 = P^T A_l P for 2 x 2 x 2 aggregation: each child's stencil entries land in the offset
    of their parents."""
    cc = wp.tid()
    X = cell_xyz(cc, dims_c)
    acc = vec27()
    for ch in range(8):
        x = 2 * X[0] + (ch & 1)
        y = 2 * X[1] + ((ch >> 1) & 1)
        z = 2 * X[2] + ((ch >> 2) & 1)
        f = cell_id(dims_f, x, y, z)
        if f >= 0:
            for o in range(STENCIL):
                v = a_f[o, f]
                if v != 0.0:
                    nx = x + (o % 3) - 1
                    ny = y + ((o // 3) % 3) - 1
                    nz = z + (o // 9) - 1
                    # floor division by 2 of a coordinate >= -1
                    po = offset_slot((nx + 2) // 2 - 1 - X[0], (ny + 2) // 2 - 1 - X[1], (nz + 2) // 2 - 1 - X[2])
                    acc[po] = acc[po] + v
    for o in range(STENCIL):
        a_c[o, cc] = acc[o]
    inv_d_c[cc] = wp.where(acc[CENTER] > 0.0, 1.0 / acc[CENTER], 0.0)


# ---- the cycle ------------------------------------------------------------------------------------------

@wp.kernel
def fine_jacobi(inv_diag: wp.array(dtype=float), omega: float, r: wp.array(dtype=float), x: wp.array(dtype=float)):
    """x = w D^-1 r: the damped-Jacobi pre-smoothing step from zero."""
    i = wp.tid()
    x[i] = omega * inv_diag[i] * r[i]


@wp.kernel
def restrict_fine(rank_lo: wp.array(dtype=wp.int32), rank_hi: wp.array(dtype=wp.int32),
                  cell_of_rank: wp.array(dtype=wp.int32), res: wp.array(dtype=float), r_c: wp.array(dtype=float)):
    c = wp.tid()
    s = float(0.0)
    for r in range(rank_lo[c], rank_hi[c]):
        if cell_of_rank[r] == c:
            s += res[r]
    r_c[c] = s


@wp.func
def coarse_residual(a: wp.array2d(dtype=float), inv_d: wp.array(dtype=float), dims: wp.vec3i, omega: float,
                    r: wp.array(dtype=float), c: int):
    """r_c - A x_c at cell c for x = w D^-1 r."""
    p = cell_xyz(c, dims)
    s = float(0.0)
    for o in range(STENCIL):
        v = a[o, c]
        if v != 0.0:
            j = stencil_neighbor(dims, p, o)
            s += v * omega * inv_d[j] * r[j]
    return r[c] - s


@wp.kernel
def coarse_down(
    a: wp.array2d(dtype=float),
    inv_d: wp.array(dtype=float),
    dims_f: wp.vec3i,
    omega: float,
    r: wp.array(dtype=float),
    dims_c: wp.vec3i,
    r_c: wp.array(dtype=float),
):
    """Restricted residual of the pre-smoothed level: the sum of the children's residuals."""
    cc = wp.tid()
    X = cell_xyz(cc, dims_c)
    s = float(0.0)
    for ch in range(8):
        f = cell_id(dims_f, 2 * X[0] + (ch & 1), 2 * X[1] + ((ch >> 1) & 1), 2 * X[2] + ((ch >> 2) & 1))
        if f >= 0:
            if inv_d[f] > 0.0:
                s += coarse_residual(a, inv_d, dims_f, omega, r, f)
    r_c[cc] = s


@wp.func
def prolonged_guess(inv_d: wp.array(dtype=float), dims_f: wp.vec3i, omega: float, scale: float,
                    r: wp.array(dtype=float), e_c: wp.array(dtype=float), dims_c: wp.vec3i, f: int):
    p = cell_xyz(f, dims_f)
    return omega * inv_d[f] * r[f] + scale * e_c[cell_id(dims_c, p[0] // 2, p[1] // 2, p[2] // 2)]


@wp.kernel
def coarse_up(
    a: wp.array2d(dtype=float),
    inv_d: wp.array(dtype=float),
    dims_f: wp.vec3i,
    omega: float,
    scale: float,
    r: wp.array(dtype=float),
    e_c: wp.array(dtype=float),
    dims_c: wp.vec3i,
    x: wp.array(dtype=float),
):
    """x = y + w D^-1 (r - A y), y = w D^-1 r + scale P e_c: coarse correction, then post-smoothing."""
    c = wp.tid()
    if inv_d[c] == 0.0:
        x[c] = 0.0
        return
    p = cell_xyz(c, dims_f)
    s = float(0.0)
    for o in range(STENCIL):
        v = a[o, c]
        if v != 0.0:
            j = stencil_neighbor(dims_f, p, o)
            s += v * prolonged_guess(inv_d, dims_f, omega, scale, r, e_c, dims_c, j)
    y = prolonged_guess(inv_d, dims_f, omega, scale, r, e_c, dims_c, c)
    x[c] = y + omega * inv_d[c] * (r[c] - s)


@wp.kernel
def coarsest_sweep(
    a: wp.array2d(dtype=float),
    inv_d: wp.array(dtype=float),
    dims: wp.vec3i,
    omega: float,
    r: wp.array(dtype=float),
    x_in: wp.array(dtype=float),
    first: int,
    x_out: wp.array(dtype=float),
):
    """One damped-Jacobi sweep on the coarsest grid (``first``: from x = 0)."""
    c = wp.tid()
    if first != 0:
        x_out[c] = omega * inv_d[c] * r[c]
        return
    p = cell_xyz(c, dims)
    s = float(0.0)
    for o in range(STENCIL):
        v = a[o, c]
        if v != 0.0:
            j = stencil_neighbor(dims, p, o)
            s += v * x_in[j]
    x_out[c] = x_in[c] + omega * inv_d[c] * (r[c] - s)


@wp.kernel
def fine_prolong(cell_of_rank: wp.array(dtype=wp.int32), inv_diag: wp.array(dtype=float), omega: float,
                 scale: float, r: wp.array(dtype=float), e_c: wp.array(dtype=float), y: wp.array(dtype=float)):
    i = wp.tid()
    g = omega * inv_diag[i] * r[i]
    c = cell_of_rank[i]
    if c >= 0:
        g += scale * e_c[c]
    y[i] = g


@wp.kernel
def fine_postsmooth(
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    diag: wp.array(dtype=float),
    inv_diag: wp.array(dtype=float),
    omega: float,
    r: wp.array(dtype=float),
    y: wp.array(dtype=float),
    z: wp.array(dtype=float),
):
    """z = y + w D^-1 (r - K y)."""
    i = wp.tid()
    z[i] = y[i] + omega * inv_diag[i] * (r[i] - ell_row(cols, vals, row_len, diag, y, i))
