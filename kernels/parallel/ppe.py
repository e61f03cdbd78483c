"""The PPE's conjugate gradients over the rows a rank owns (device code of ``warp_sphdem.parallel.ppe``).

Every vector has one entry per row of the rank's assembled system (rank space). ``own`` is 1 on the rows of
the particles this rank owns, 0 elsewhere: the products and updates run over the owned rows, the other
rows of a search direction hold the owners' values (the halo exchange), and the dot products sum the owned
rows only, in float64, into ``out`` (summed over the ranks on the host).
"""

import warp as wp

from warp_sphdem.kernels.solvers.pcg import ell_row

wp.set_module_options({"enable_backward": False})


@wp.kernel
def residual(cols: wp.array2d(dtype=wp.int32), vals: wp.array2d(dtype=float), row_len: wp.array(dtype=wp.int32),
             diag: wp.array(dtype=float), own: wp.array(dtype=float), b: wp.array(dtype=float),
             x: wp.array(dtype=float), r: wp.array(dtype=float)):
    """r = b - K x on the owned rows, 0 elsewhere."""
    i = wp.tid()
    if own[i] == 0.0:
        r[i] = 0.0
        return
    r[i] = b[i] - ell_row(cols, vals, row_len, diag, x, i)


@wp.kernel
def product(cols: wp.array2d(dtype=wp.int32), vals: wp.array2d(dtype=float), row_len: wp.array(dtype=wp.int32),
            diag: wp.array(dtype=float), own: wp.array(dtype=float), d: wp.array(dtype=float),
            q: wp.array(dtype=float), out: wp.array(dtype=wp.float64)):
    """q = K d on the owned rows (0 elsewhere); out[0] += d.q."""
    i = wp.tid()
    if own[i] == 0.0:
        q[i] = 0.0
        return
    qi = ell_row(cols, vals, row_len, diag, d, i)
    q[i] = qi
    wp.atomic_add(out, 0, wp.float64(d[i]) * wp.float64(qi))


@wp.kernel
def jacobi(own: wp.array(dtype=float), inv_diag: wp.array(dtype=float), r: wp.array(dtype=float),
           z: wp.array(dtype=float)):
    """z = D^-1 r on the owned rows, 0 elsewhere."""
    i = wp.tid()
    z[i] = own[i] * inv_diag[i] * r[i]


@wp.kernel
def mask(own: wp.array(dtype=float), z: wp.array(dtype=float)):
    """z = 0 off the owned rows (a preconditioner's output)."""
    i = wp.tid()
    if own[i] == 0.0:
        z[i] = 0.0


@wp.kernel
def dots(own: wp.array(dtype=float), a: wp.array(dtype=float), b: wp.array(dtype=float), c: wp.array(dtype=float),
         out: wp.array(dtype=wp.float64)):
    """out[0] += a.a, out[1] += a.b, out[2] += c.c over the owned rows."""
    i = wp.tid()
    if own[i] == 0.0:
        return
    ai = wp.float64(a[i])
    wp.atomic_add(out, 0, ai * ai)
    wp.atomic_add(out, 1, ai * wp.float64(b[i]))
    ci = wp.float64(c[i])
    wp.atomic_add(out, 2, ci * ci)


@wp.kernel
def update(own: wp.array(dtype=float), alpha: float, d: wp.array(dtype=float), q: wp.array(dtype=float),
           x: wp.array(dtype=float), r: wp.array(dtype=float)):
    """x += alpha d, r -= alpha q on the owned rows."""
    i = wp.tid()
    if own[i] == 0.0:
        return
    x[i] = x[i] + alpha * d[i]
    r[i] = r[i] - alpha * q[i]


@wp.kernel
def direction(own: wp.array(dtype=float), beta: float, z: wp.array(dtype=float), d: wp.array(dtype=float)):
    """d = z + beta d on the owned rows (the other rows keep their owners' values until the next exchange)."""
    i = wp.tid()
    if own[i] == 0.0:
        return
    d[i] = z[i] + beta * d[i]


@wp.kernel
def to_particles(own: wp.array(dtype=float), perm: wp.array(dtype=wp.int32), x: wp.array(dtype=float),
                 pressure: wp.array(dtype=float)):
    """P of the owned particles from the solution (rank row i is particle perm[i])."""
    i = wp.tid()
    if own[i] == 0.0:
        return
    pressure[perm[i]] = x[i]


@wp.kernel
def own_rows(owned: wp.array(dtype=wp.int32), rank_of: wp.array(dtype=wp.int32), own: wp.array(dtype=float)):
    """own[row of particle i] = 1 where this rank owns particle i, else 0."""
    i = wp.tid()
    own[rank_of[i]] = float(owned[i])


@wp.kernel
def held_out(dirichlet: wp.array(dtype=wp.int32), owned: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32)):
    """The rank-local multigrid's Dirichlet flags: the particles of other ranks held out of every aggregate."""
    i = wp.tid()
    out[i] = dirichlet[i]
    if i < owned.shape[0] and owned[i] == 0:
        out[i] = 1
