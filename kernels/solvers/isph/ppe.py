"""Pressure Poisson equation of the stabilised ISPH (paper eq. 19), assembled on the device.

The discrete equation at a water particle i is eq. 14 applied to P,

    sum_j c_ij (P_i - P_j) = C_r/eps (rho_f/dt <div v*_i> + alpha (eps rho_f - <rho_i>)/dt^2),

with c_ij <= 0 from :func:`laplacian_coefficient`. c_ij carries the neighbour's mass m_j, so -L is
symmetric only where the masses are equal; pore water (mass eps rho_f V, fitted per particle by the
coupling) makes it unsymmetric, which stalls CG once a strong preconditioner (the multigrid) has removed
the symmetric part's ill-conditioning. Row i is therefore scaled by s_i = m_i / m_0 (m_0 the clear-water
mass, ``SphParams.mass_ref``): K = -S L, b = S (rhs) with K_ij = m_i m_j (...) / m_0 symmetric, positive
definite once Dirichlet rows exist, with the same solution, so conjugate gradients applies. Where the
masses are equal s_i = 1 exactly and the system is eq. 14 as written. Further:

- free-surface particles (number-density criterion, see ``predictor``) and retired ones are Dirichlet
  rows P = 0 (identity row, no column coupling: neighbours add |c_ij| to their diagonal only);
- wall/dummy neighbours (mass eps_i rho_f d^3 as seen by i, ``wall_mass_seen``) carry the pairwise
  mirror P_w = P_i + :func:`wall_pressure_offset` (``water.wall_pressure = "mirror"``, and on the first
  step: only b gains c_iw times the offset), or a known P_w extrapolated by
  :func:`wall_pressure_extrapolate` (Adami, Hu & Adams 2012, J. Comput. Phys. 231:7057, eq. 27) from the
  previous step's pressures (K_ii gains |c_iw|, b gains |c_iw| P_w). They are lagged one step because
  unknown wall pressures would couple i to f through c_iw W_wf / sum W, which is not symmetric; the
  offsets use this step's v*, so the no-penetration condition acts without lag;
- a closed box has no free surface and K has the constant null space; then the first active particle
  (lowest index) is pinned to P = 0, i.e. pressure is gauge pressure relative to it.

``ppe_assemble`` stores K's rows in rank space (water particles numbered in cell order, ``fluid_ranks``)
as the slot-major ELL matrix of ``kernels.solvers.pcg``, so that a row's columns gather from nearby
memory whatever order the particles are stored in.
"""

import warp as wp

# forward only (halves compile time); max_unroll 1 as in kernels.neighbors
wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from warp_sphdem.kernels.neighbors import Grid, NeighborList, grid_query, grid_query_next
from warp_sphdem.kernels.solvers.isph.kernel import (SphParams, bspline_w, divergence_pair, grad_w, inertial_coefficient,
                         laplacian_coefficient, wall_mass_seen, wall_pressure_offset)


@wp.func
def density_error(rho_i: float, rho_0: float):
    """rho_0 - <rho_i> of eq. 19 (kg/m^3), counted only where negative (compression).

    The kernel sum of a particle within 2.4 d of the free surface is cut by the surface and reads low
    without any expansion (down to ~0.8 rho_0 on the surface layer, 0.95-1 on the layers below it), and
    a relaxation source there compresses the surface region (measured: -4 % volume in the a/8 dam break
    with alpha = 0, the spurious source adds to it). A truncated support can only lower the sum, so an
    excess over rho_0 is unambiguous compression: that part is relaxed (the density-invariance idea of
    Shao & Lo 2003 and Asai et al. 2012, restricted to the sign the summation density measures)."""
    return wp.min(rho_0 - rho_i, 0.0)


@wp.func
def is_dirichlet(i: int, active: wp.array(dtype=wp.int32), free_surface: wp.array(dtype=wp.int32),
                 fs_count: wp.array(dtype=wp.int32), pin: wp.array(dtype=wp.int32)):
    if active[i] == 0 or free_surface[i] != 0:
        return 1
    if fs_count[0] == 0 and i == pin[0]:
        return 1
    return 0


@wp.kernel
def mark_dirichlet(
    prm: SphParams,
    active: wp.array(dtype=wp.int32),
    free_surface: wp.array(dtype=wp.int32),
    fs_count: wp.array(dtype=wp.int32),
    pin: wp.array(dtype=wp.int32),
    dirichlet: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    dirichlet[i] = is_dirichlet(i, active, free_surface, fs_count, pin)


@wp.kernel
def set_wall_mode(have_p: wp.array(dtype=wp.int32), extrapolate: int, wall_mode: wp.array(dtype=wp.int32)):
    """1: walls carry the extrapolated P_w of this step (``water.wall_pressure = "extrapolated"`` and a
    previous pressure exists), 0: pairwise mirror."""
    wall_mode[0] = wp.where(have_p[0] != 0 and extrapolate != 0, 1, 0)


@wp.kernel
def wall_pressure_extrapolate(
    grid: Grid,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    porosity: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    free_surface: wp.array(dtype=wp.int32),
    v_star: wp.array(dtype=wp.vec3),
    dt: float,
    wall_p: wp.array(dtype=float),
):
    """Pressure P_w (Pa) of each wall/dummy particle w, Adami, Hu & Adams (2012) eq. 27,

        P_w = sum_f W_wf (P_f + rho_f (g - a_w) . r_wf) / sum_f W_wf,     r_wf = x_w - x_f,

    over the water particles f within the kernel radius of w. The term rho_f (g - a_w) . r_wf is written
    for the projection as :func:`wall_pressure_offset` (x_f -> x_w): hydrostatic along the wall, and
    across it the Neumann gradient rho_f C_r/eps (v*_f . n)/dt that cancels f's normal velocity (at rest
    exactly rho_f g . r_wf, eq. 27 with a resting wall). Unlike the pairwise mirror P_i + offset, the
    Shepard average of the water pressures carries the field's actual slope along the wall (in a flowing
    bed the drag makes it steeper than hydrostatic). P_f: the last solved pressure (lagged, see the module
    docstring). A wall particle without water in reach keeps P_w = 0 (no water particle sees it)."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i < prm.n_fluid:
        return
    xw = x_all[i]
    nw = wall_normal[i - prm.n_fluid]
    r2max = prm.radius * prm.radius
    num = float(0.0)
    den = float(0.0)
    q = grid_query(grid, xw)
    while True:
        q = grid_query_next(grid, q)
        j = q.index
        if j < 0:
            break
        if j < prm.n_fluid:
            if active[j] != 0:
                xj = x_all[j]
                xwj = xw - xj
                r2 = wp.dot(xwj, xwj)
                if r2 < r2max:
                    w = bspline_w(wp.sqrt(r2), prm.h)
                    off = wall_pressure_offset(xj, xw, nw, v_star[j], prm.gravity, prm.rho_f, dt,
                                               free_surface[j], porosity[j])
                    num += w * (pressure[j] + off)
                    den += w
    p = float(0.0)
    if den > 0.0:
        p = num / den
    wall_p[i - prm.n_fluid] = p


@wp.kernel
def ppe_assemble(
    grid: Grid,
    nl: NeighborList,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    mass: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    density: wp.array(dtype=float),
    v_star: wp.array(dtype=wp.vec3),
    dt: float,
    dirichlet: wp.array(dtype=wp.int32),
    have_p: wp.array(dtype=wp.int32),
    wall_mode: wp.array(dtype=wp.int32),
    wall_p: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    rank_of: wp.array(dtype=wp.int32),
    capacity: int,
    cols: wp.array2d(dtype=wp.int32),
    vals: wp.array2d(dtype=float),
    row_len: wp.array(dtype=wp.int32),
    overflow: wp.array(dtype=wp.int32),
    rhs: wp.array(dtype=float),
    diag: wp.array(dtype=float),
    inv_diag: wp.array(dtype=float),
    x0: wp.array(dtype=float),
):
    """Right-hand side b, diagonal and off-diagonal entries of K (eq. 19) in one walk over the list,
    which shares each c_ij between the diagonal and its column. Rows are ranks (list row = rank), columns
    the neighbours' ranks, ELLPACK stored slot-major (``vals[s, r]``) so that consecutive threads of
    ``ell_matvec`` read consecutive words (coalesced on a GPU; a row-major layout strides by ``capacity``
    words); slots past ``row_len`` are not written; Dirichlet neighbours add to K_ii only. b, K_ii, 1/K_ii
    and the CG start ``x0`` (the last P) go to row ``rank_of[i]``. Dirichlet rows get b = 0, K_ii = 1,
    P = 0."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i >= prm.n_fluid:
        return
    o = rank_of[i]
    row = nl.row_of_slot[slot]
    if dirichlet[i] != 0:
        rhs[o] = 0.0
        diag[o] = 1.0
        inv_diag[o] = 1.0
        pressure[i] = 0.0
        x0[o] = 0.0
        row_len[row] = 0
        return
    xi = x_all[i]
    vi = v_star[i]
    rho_i = density[i]
    eps = porosity[i]
    s_i = mass[i] / prm.mass_ref  # the row scale that makes K symmetric (module docstring)
    m_wall = wall_mass_seen(prm.wall_mass, eps)
    kii = float(0.0)
    kff = float(0.0)
    div = float(0.0)
    wall = float(0.0)
    n = int(0)
    extrapolated = wall_mode[0] != 0
    for k in range(nl.count[row]):
        j = nl.nbr[k, row]
        if j != i:
            xij = xi - x_all[j]
            if j < prm.n_fluid:
                cij = laplacian_coefficient(xij, mass[j], rho_i, density[j], prm.h, prm.eta2)
                kii -= cij
                kff -= cij
                div += divergence_pair(vi, v_star[j], mass[j], rho_i, grad_w(xij, prm.h))
                if dirichlet[j] == 0:
                    if n < capacity:
                        cols[n, row] = rank_of[j]
                        vals[n, row] = cij * s_i
                        n += 1
                    else:
                        wp.atomic_max(overflow, 0, 1)
            else:
                # walls carry the water's v*: no divergence share; the Neumann offset
                # of the mirrored pressure goes to b
                cij = laplacian_coefficient(xij, m_wall, rho_i, rho_i, prm.h, prm.eta2)
                if extrapolated:
                    # known P_w (eq. 27 of Adami et al. 2012): diagonal and b
                    kii -= cij
                    wall -= cij * wall_p[j - prm.n_fluid]
                else:
                    off = wall_pressure_offset(xi, x_all[j], wall_normal[j - prm.n_fluid], vi,
                                               prm.gravity, prm.rho_f, dt, 0, eps)
                    # P_w = P_i + off, unclamped: above the water line that is
                    # negative, the linear extension of the hydrostatic field, so a
                    # linear P satisfies the truncated rows near the surface (a
                    # P_w = 0 there acts as a second free surface and pulls P down)
                    wall -= cij * off
    row_len[row] = n
    src = inertial_coefficient(eps) / eps * (prm.rho_f / dt * div
                                              + prm.relaxation * density_error(rho_i, eps * prm.rho_f) / (dt * dt))
    b = -src + wall
    if kff <= 0.0:
        # no water neighbour at all: nothing couples this particle (nor lists it); hold it at P = 0
        b = 0.0
        kii = 1.0
        s_i = 1.0
        dirichlet[i] = 1
        pressure[i] = 0.0
    rhs[o] = b * s_i
    diag[o] = kii * s_i
    inv_diag[o] = 1.0 / (kii * s_i)
    x0[o] = pressure[i]


@wp.kernel
def mark_pressure_known(have_p: wp.array(dtype=wp.int32)):
    have_p[0] = 1


@wp.kernel
def fluid_flags(grid: Grid, n_fluid: int, flag: wp.array(dtype=wp.int32)):
    """1 at the sorted slots that hold a water particle (walls 0): its exclusive scan is the rank."""
    slot = wp.tid()
    flag[slot] = wp.where(grid.sorted_ids[slot] < n_fluid, 1, 0)


@wp.kernel
def fluid_ranks(grid: Grid, n_fluid: int, rank_scan: wp.array(dtype=wp.int32), rank_of: wp.array(dtype=wp.int32),
                perm: wp.array(dtype=wp.int32)):
    """Water particles numbered in cell order (``rank_of[i]``, inverse ``perm``): rows of the ranked
    PPE, so that a row's columns are ranks of nearby particles and the CG vectors they gather sit in a few
    cache lines instead of anywhere in particle order."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i < n_fluid:
        r = rank_scan[slot]
        rank_of[i] = r
        perm[r] = i


@wp.kernel
def from_rank_space(perm: wp.array(dtype=wp.int32), x_r: wp.array(dtype=float), pressure: wp.array(dtype=float)):
    r = wp.tid()
    pressure[perm[r]] = x_r[r]
