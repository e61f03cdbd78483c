"""ISPH predictor stage (device code): packing, particle density and free surface, predicted velocity.

Passes, in order (each reads only what the previous completed):

1. ``pack_positions``: water positions and activity into the packed arrays that also hold the fixed
   wall/dummy particles (indices ``>= n_fluid``), so one neighbour grid serves both.
2. ``density_and_surface``: SPH particle density rho_i (eq. 11 with phi = rho), the number-density ratio
   rho_i / (eps_i rho_f) and the free-surface flag (ratio < threshold: Koshizuka & Oka 1996, Nucl. Sci.
   Eng. 123; Asai et al. 2012, J. Appl. Math. 2012:139583), and the Smagorinsky eddy viscosity.
3. ``predict_velocity``: paper eq. 16, v* = v + eps dt / C_r (g + nu_E lap v - gamma).

Velocities are Darcy velocities v_bar = eps v_f (equal to the intrinsic ones in clear water, eps = 1).
Wall/dummy particles are at rest (no-slip for viscosity) and carry the mass eps_i rho_f d^3 as seen by
particle i (``wall_mass_seen``: i's apparent density on the wall lattice).
"""

import warp as wp

# forward only (halves compile time); max_unroll 1 as in kernels.neighbors
wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from warp_sphdem.kernels.neighbors import Grid, NeighborList
from warp_sphdem.kernels.solvers.isph.kernel import (SphParams, bspline_w, effective_viscosity, grad_w, inertial_coefficient,
                         laplacian_coefficient, smagorinsky_viscosity, wall_mass_seen)


@wp.kernel
def pack_positions(
    x: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    n_fluid: int,
    x_all: wp.array(dtype=wp.vec3),
    active_all: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    x_all[i] = x[i]
    active_all[i] = active[i]


@wp.kernel
def reset_surface_counters(fs_count: wp.array(dtype=wp.int32), pin: wp.array(dtype=wp.int32)):
    fs_count[0] = 0
    pin[0] = 2147483647


@wp.kernel
def density_and_surface(
    grid: Grid,
    nl: NeighborList,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    mass: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    v: wp.array(dtype=wp.vec3),
    density: wp.array(dtype=float),
    free_surface: wp.array(dtype=wp.int32),
    nu_t: wp.array(dtype=float),
    fs_count: wp.array(dtype=wp.int32),
    pin: wp.array(dtype=wp.int32),
):
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i >= prm.n_fluid:
        return
    if active[i] == 0:
        free_surface[i] = 0
        return
    xi = x_all[i]
    vi = v[i]
    m_wall = wall_mass_seen(prm.wall_mass, porosity[i])
    rho_sum = float(0.0)
    gv = wp.mat33(0.0)
    row = nl.row_of_slot[slot]
    for k in range(nl.count[row]):
        j = nl.nbr[k, row]
        xij = xi - x_all[j]
        r2 = wp.dot(xij, xij)
        mj = m_wall
        vj = wp.vec3(0.0, 0.0, 0.0)
        if j < prm.n_fluid:
            mj = mass[j]
            vj = v[j]
        rho_sum += mj * bspline_w(wp.sqrt(r2), prm.h)
        if prm.turbulence != 0 and j != i:
            # volume m_j / rho_f: the strain rate needs no density of this pass
            gv += wp.outer(vj - vi, grad_w(xij, prm.h)) * (mj / prm.rho_f)
    rho = rho_sum * prm.density_scale
    density[i] = rho
    ratio = rho / (porosity[i] * prm.rho_f)
    fs = int(0)
    if ratio < prm.fs_threshold:
        fs = 1
        wp.atomic_add(fs_count, 0, 1)
    free_surface[i] = fs
    wp.atomic_min(pin, 0, i)
    if prm.turbulence != 0:
        nu_t[i] = smagorinsky_viscosity(gv, prm.smagorinsky, prm.delta)
    else:
        nu_t[i] = 0.0


@wp.kernel
def predict_velocity(
    grid: Grid,
    nl: NeighborList,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    mass: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    resistance: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    density: wp.array(dtype=float),
    nu_t: wp.array(dtype=float),
    dt: float,
    v_star: wp.array(dtype=wp.vec3),
):
    """Paper eq. 16; gamma (``resistance``, m/s^2) is the porous resistance of eq. 7, zero in clear water."""
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i >= prm.n_fluid:
        return
    vi = v[i]
    if active[i] == 0:
        v_star[i] = vi
        return
    xi = x_all[i]
    rho_i = density[i]
    eps = porosity[i]
    m_wall = wall_mass_seen(prm.wall_mass, eps)
    lap = wp.vec3(0.0, 0.0, 0.0)
    row = nl.row_of_slot[slot]
    for k in range(nl.count[row]):
        j = nl.nbr[k, row]
        if j != i:
            xij = xi - x_all[j]
            if j < prm.n_fluid:
                cij = laplacian_coefficient(xij, mass[j], rho_i, density[j], prm.h, prm.eta2)
                lap += (vi - v[j]) * cij
            else:
                cij = laplacian_coefficient(xij, m_wall, rho_i, rho_i, prm.h, prm.eta2)
                lap += vi * cij
    nu_e = effective_viscosity(prm.nu_w, nu_t[i], eps)
    v_star[i] = vi + (prm.gravity + lap * nu_e - resistance[i]) * (eps * dt / inertial_coefficient(eps))
