"""ISPH corrector stage (device code): paper eq. 17 and the position update.

    v^{n+1} = v* - eps dt / C_r (eps_i/rho_i) <grad P^{n+1}>  (eq. 15, 17; grad P by eq. 13; rho_i/eps_i
                                                                ~ rho_f, the apparent density over eps)
    x^{n+1} = x^n + dt v^{n+1} / eps                           (particles move with v_f = v_bar / eps)

Wall/dummy neighbours carry the pressure the PPE used for them: the extrapolated P_w of
``ppe.wall_pressure_extrapolate`` (Adami, Hu & Adams 2012 eq. 27) once a pressure exists, else (first step)
the pairwise mirror P_i + :func:`wall_pressure_offset`; that is what holds the water off the walls.
"""

import warp as wp

# forward only (halves compile time); max_unroll 1 as in kernels.neighbors
wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from warp_sphdem.kernels.guard import Boundary, face_open, in_outlet
from warp_sphdem.kernels.neighbors import Grid, NeighborList
from warp_sphdem.kernels.solvers.isph.kernel import (SphParams, corrected_gradient, correction_moment_pair, gradient_difference_pair,
                         gradient_pair, grad_w, inertial_coefficient, wall_mass_seen, wall_pressure_offset)


@wp.func
def keep_inside(b: Boundary, x: wp.vec3, v: wp.vec3, gap: float):
    """No-penetration safeguard: a water particle that would cross a solid wall plane is put back ``gap``
    inside it and loses its velocity into the wall (the floor over an open outlet excepted). The wall
    particles' pressure holds the water off the walls; where the pore water's pressure field cannot (the
    sparse, corner-cut supports of a porous bed against two walls and the floor), water particles would
    walk out of the box, trip the outside guard and leave no water to hold the grains. Only a particle
    past the plane is moved: clamping every particle within ``gap`` of a wall would hold the wall-side
    water of a narrow column (the permeameter's) in place and cut its flux by up to 20 %."""
    y = x
    u = v
    for a in range(3):
        if not face_open(b, 2 * a) and y[a] < b.lo[a]:
            if not (a == 2 and in_outlet(b, y, 0.0)):
                y[a] = b.lo[a] + gap
                u[a] = wp.max(u[a], 0.0)
        if not face_open(b, 2 * a + 1) and y[a] > b.hi[a]:
            y[a] = b.hi[a] - gap
            u[a] = wp.min(u[a], 0.0)
    return y, u


@wp.kernel
def correct_and_move(
    grid: Grid,
    nl: NeighborList,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    mass: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    density: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    free_surface: wp.array(dtype=wp.int32),
    v_star: wp.array(dtype=wp.vec3),
    wall_mode: wp.array(dtype=wp.int32),
    wall_p: wp.array(dtype=float),
    dt: float,
    bnd: Boundary,
    wall_gap: float,
    v: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
):
    slot = wp.tid()
    i = grid.sorted_ids[slot]
    if i >= prm.n_fluid:
        return
    if active[i] == 0:
        return
    xi = x_all[i]
    vs = v_star[i]
    rho_i = density[i]
    p_i = pressure[i]
    eps = porosity[i]
    m_wall = wall_mass_seen(prm.wall_mass, eps)
    gp = wp.vec3(0.0, 0.0, 0.0)
    raw = wp.vec3(0.0, 0.0, 0.0)
    bm = wp.mat33(0.0)
    wall_vol = m_wall / (eps * prm.rho_f)  # d^3: the wall lattice's volume per particle
    extrapolated = wall_mode[0] != 0
    row = nl.row_of_slot[slot]
    for k in range(nl.count[row]):
        j = nl.nbr[k, row]
        if j != i:
            xij = xi - x_all[j]
            gw = grad_w(xij, prm.h)
            if j < prm.n_fluid:
                pj = pressure[j]
                vol_j = mass[j] / density[j]
                gp += gradient_pair(p_i, pj, mass[j], rho_i, density[j], gw)
            else:
                if extrapolated:
                    pj = wall_p[j - prm.n_fluid]
                else:
                    pj = p_i + wall_pressure_offset(xi, x_all[j], wall_normal[j - prm.n_fluid],
                                                    vs, prm.gravity, prm.rho_f, dt,
                                                    free_surface[i], eps)
                vol_j = wall_vol
                gp += gradient_pair(p_i, pj, m_wall, rho_i, rho_i, gw)
            raw += gradient_difference_pair(p_i, pj, vol_j, gw)
            bm += correction_moment_pair(xij, vol_j, gw)
    # eq. 13's rho_i prefactor reads eps rho_f in a bed; eq. 17 has rho_f: divide by rho_i / eps (= rho_f
    # at the bed's apparent density), else the pressure force is 1/eps too large there and the projection
    # leaves div v_bar = (1 - 1/eps) div v_bar*
    rho_div = rho_i / eps
    if prm.gradient_correction != 0:
        # consistent also where the free surface cuts the support (eq. 13 gives a surface particle about
        # half of rho g); eq. 17 then as written, with 1/rho_f
        gp = corrected_gradient(bm, raw, prm.correction_det_min)
        rho_div = prm.rho_f
    # eq. 13 (correction off): 1/(rho_i/eps) rather than eq. 17's 1/rho_f: with eq. 13's rho_i prefactor the
    # pair forces in clear water are then m_i m_j (P_i/rho_i^2 + P_j/rho_j^2) grad W, equal and opposite
    vn = vs - gp * (eps * dt / (inertial_coefficient(eps) * rho_div))
    xn, vn = keep_inside(bnd, xi + vn * (dt / eps), vn, wall_gap)
    v[i] = vn
    x[i] = xn
