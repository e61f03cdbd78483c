"""ISPH corrector stage (device code): paper eq. 17 and the position update.

    v^{n+1} = v* - eps dt / C_r (1/rho_i) <grad P^{n+1}>      (eq. 15, 17; grad P by eq. 13)
    x^{n+1} = x^n + dt v^{n+1} / eps                           (particles move with v_f = v_bar / eps)

Wall/dummy neighbours carry the mirrored pressure P_i + :func:`wall_pressure_offset` (the same offset
the PPE used for b), which is what holds the water off the walls.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: halves compile time

from .neighbors import Grid, grid_cell, grid_cell_id
from .sph_kernel import SphParams, gradient_pair, grad_w, inertial_coefficient, wall_pressure_offset


@wp.kernel
def correct_and_move(
    grid: Grid,
    prm: SphParams,
    x_all: wp.array(dtype=wp.vec3),
    wall_normal: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    mass: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    density: wp.array(dtype=float),
    pressure: wp.array(dtype=float),
    v_star: wp.array(dtype=wp.vec3),
    dt: float,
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
    r2max = prm.radius * prm.radius
    gp = wp.vec3(0.0, 0.0, 0.0)
    c = grid_cell(grid, xi)
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                cid = grid_cell_id(grid, c, dx, dy, dz)
                if cid >= 0:
                    for k in range(grid.cell_start[cid], grid.cell_end[cid]):
                        j = grid.sorted_ids[k]
                        if j != i:
                            xij = xi - x_all[j]
                            if wp.dot(xij, xij) < r2max:
                                gw = grad_w(xij, prm.h)
                                if j < prm.n_fluid:
                                    gp += gradient_pair(p_i, pressure[j], mass[j], rho_i, density[j], gw)
                                else:
                                    pw = wp.max(p_i + wall_pressure_offset(xi, x_all[j], wall_normal[j - prm.n_fluid],
                                                                           vs, prm.gravity, prm.rho_f, dt), 0.0)
                                    gp += gradient_pair(p_i, pw, prm.wall_mass, rho_i, rho_i, gw)
    eps = porosity[i]
    # 1/rho_i rather than eq. 17's 1/rho_f: with eq. 13's rho_i prefactor the pair forces are then
    # m_i m_j (P_i/rho_i^2 + P_j/rho_j^2) grad W, equal and opposite; with 1/rho_f a free-surface particle
    # (rho_i < rho_f, cut support) would feel only rho_i/rho_f of the push that holds it up
    vn = vs - gp * (eps * dt / (inertial_coefficient(eps) * rho_i))
    v[i] = vn
    x[i] = xi + vn * (dt / eps)
