"""SPH-DEM coupling through the interaction-force model (paper section 2, eq. 1-10, 20-21): device code.

One coupling pass per SPH step, in three kernels:

1. ``porosity_at_fluid``: porosity eps_j = 1 - sum_i V_s,i W(r_ij) at each water particle j (solid volume
   fraction by kernel interpolation over soil particles i, clamped to [eps_min, 1]) and the local solid
   velocity (volume-weighted Shepard average).
2. ``fluid_at_soil``: at each soil particle i, the Shepard weights w_ij = V_j W(r_ij) over water particles
   (V_j = m_j / (eps_j rho_f), the bulk volume a water particle stands for), the interpolated intrinsic
   fluid velocity v_f and porosity, and the pressure gradient; from them the drag (eq. 21, closure in
   :mod:`closures`) and the buoyancy -grad P V_s (eq. 20). Also the particle's saturation: 1 where the
   Shepard sum S_i = sum_j w_ij shows it is surrounded by water.
3. ``reaction_on_fluid``: each water particle j takes back f_j = -sum_i F_d,i w_ij / S_i. Because
   sum_j w_ij / S_i = 1 for every soil particle, the forces on water and soil are exactly opposite
   (action and reaction) up to round-off, however the particles are arranged. The fluid's resistance
   field (per unit mass, subtracted in the predictor eq. 16) is gamma_j = -f_j / m_j.

Buoyancy is the fluid pressure acting on the grain's volume; in the unified equation the fluid side of it
is already carried by the porosity in the continuity equation, so it has no separate reaction.
"""

import warp as wp

from .closures import particle_drag
from .neighbors import Grid, grid_cell, grid_row_range
from .sph_kernel import bspline_w, grad_w


@wp.kernel
def porosity_at_fluid(
    soil_grid: Grid,
    xs: wp.array(dtype=wp.vec3),
    vs: wp.array(dtype=wp.vec3),
    rs: wp.array(dtype=float),
    active_s: wp.array(dtype=wp.int32),
    xf: wp.array(dtype=wp.vec3),
    active_f: wp.array(dtype=wp.int32),
    h: float,
    eps_min: float,
    porosity: wp.array(dtype=float),
    solid_velocity: wp.array(dtype=wp.vec3),
):
    j = wp.tid()
    if active_f[j] == 0:
        return
    xj = xf[j]
    support2 = 4.0 * h * h
    phi = float(0.0)
    vsum = wp.vec3(0.0, 0.0, 0.0)
    c = grid_cell(soil_grid, xj)
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            rng = grid_row_range(soil_grid, c, dy, dz)
            for k in range(rng[0], rng[1]):
                i = soil_grid.sorted_ids[k]
                d = xs[i] - xj
                r2 = wp.dot(d, d)
                if r2 < support2:
                    ri = rs[i]
                    w = (4.0 / 3.0) * wp.pi * ri * ri * ri * bspline_w(wp.sqrt(r2), h)
                    phi += w
                    vsum += w * vs[i]
    porosity[j] = wp.clamp(1.0 - phi, eps_min, 1.0)
    if phi > 0.0:
        solid_velocity[j] = vsum / phi
    else:
        solid_velocity[j] = wp.vec3(0.0, 0.0, 0.0)


@wp.struct
class DragParams:
    rho_f: float  # kg/m^3
    nu: float  # m^2/s
    alpha_c: float  # Ergun linear constant (eq. 5)
    beta_c: float  # Ergun non-linear constant (eq. 6)
    eps_switch: float  # Ergun / Wen-Yu switch porosity
    eps_min: float
    h: float  # m, SPH B-spline parameter (support 2 h)
    saturation_full: float  # Shepard sum at which a grain counts as fully submerged


@wp.kernel
def fluid_at_soil(
    water_grid: Grid,
    xf: wp.array(dtype=wp.vec3),
    vf: wp.array(dtype=wp.vec3),
    pf: wp.array(dtype=float),
    mf: wp.array(dtype=float),
    eps_f: wp.array(dtype=float),
    active_f: wp.array(dtype=wp.int32),
    xs: wp.array(dtype=wp.vec3),
    vs: wp.array(dtype=wp.vec3),
    rs: wp.array(dtype=float),
    active_s: wp.array(dtype=wp.int32),
    prm: DragParams,
    drag: wp.array(dtype=wp.vec3),
    buoyancy: wp.array(dtype=wp.vec3),
    shepard: wp.array(dtype=float),
    saturation: wp.array(dtype=float),
):
    i = wp.tid()
    drag[i] = wp.vec3(0.0, 0.0, 0.0)
    buoyancy[i] = wp.vec3(0.0, 0.0, 0.0)
    shepard[i] = 0.0
    if active_s[i] == 0:
        return
    xi = xs[i]
    h = prm.h
    support2 = 4.0 * h * h
    s = float(0.0)
    u = wp.vec3(0.0, 0.0, 0.0)
    e = float(0.0)
    p = float(0.0)
    c = grid_cell(water_grid, xi)
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            rng = grid_row_range(water_grid, c, dy, dz)
            for k in range(rng[0], rng[1]):
                j = water_grid.sorted_ids[k]
                if active_f[j] != 0:
                    d = xi - xf[j]
                    r2 = wp.dot(d, d)
                    if r2 < support2:
                        ej = eps_f[j]
                        w = mf[j] / (ej * prm.rho_f) * bspline_w(wp.sqrt(r2), h)
                        s += w
                        u += w * vf[j] / ej  # intrinsic velocity from the Darcy velocity v_bar = eps v
                        e += w * ej
                        p += w * pf[j]
    shepard[i] = s
    saturation[i] = wp.min(s / prm.saturation_full, 1.0)
    if s <= 0.0:
        return
    u = u / s
    e = wp.clamp(e / s, prm.eps_min, 1.0)
    p = p / s
    # pressure gradient at the grain, difference form with the interpolated pressure (zero for uniform P)
    gp = wp.vec3(0.0, 0.0, 0.0)
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            rng = grid_row_range(water_grid, c, dy, dz)
            for k in range(rng[0], rng[1]):
                j = water_grid.sorted_ids[k]
                if active_f[j] != 0:
                    d = xi - xf[j]
                    if wp.dot(d, d) < support2:
                        vj = mf[j] / (eps_f[j] * prm.rho_f)
                        gp += vj * (pf[j] - p) * grad_w(d, h)
    # the kernel sum is < 1 near the free surface: normalise so the gradient of a linear field is exact
    gp = gp / wp.max(s, 1.0e-6)
    ri = rs[i]
    vol = (4.0 / 3.0) * wp.pi * ri * ri * ri
    drag[i] = particle_drag(e, u - vs[i], prm.nu, prm.rho_f, 2.0 * ri, vol, prm.alpha_c, prm.beta_c, prm.eps_switch)
    buoyancy[i] = -gp * vol


@wp.kernel
def reaction_on_fluid(
    soil_grid: Grid,
    xs: wp.array(dtype=wp.vec3),
    drag: wp.array(dtype=wp.vec3),
    shepard: wp.array(dtype=float),
    active_s: wp.array(dtype=wp.int32),
    xf: wp.array(dtype=wp.vec3),
    mf: wp.array(dtype=float),
    eps_f: wp.array(dtype=float),
    active_f: wp.array(dtype=wp.int32),
    rho_f: float,
    h: float,
    force_on_fluid: wp.array(dtype=wp.vec3),
    resistance: wp.array(dtype=wp.vec3),
):
    j = wp.tid()
    force_on_fluid[j] = wp.vec3(0.0, 0.0, 0.0)
    resistance[j] = wp.vec3(0.0, 0.0, 0.0)
    if active_f[j] == 0:
        return
    xj = xf[j]
    support2 = 4.0 * h * h
    vj = mf[j] / (eps_f[j] * rho_f)
    f = wp.vec3(0.0, 0.0, 0.0)
    c = grid_cell(soil_grid, xj)
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            rng = grid_row_range(soil_grid, c, dy, dz)
            for k in range(rng[0], rng[1]):
                i = soil_grid.sorted_ids[k]
                si = shepard[i]
                if active_s[i] != 0 and si > 0.0:
                    d = xs[i] - xj
                    r2 = wp.dot(d, d)
                    if r2 < support2:
                        f -= drag[i] * (vj * bspline_w(wp.sqrt(r2), h) / si)
    force_on_fluid[j] = f
    resistance[j] = -f / mf[j]


@wp.kernel
def add_external_force(
    drag: wp.array(dtype=wp.vec3),
    buoyancy: wp.array(dtype=wp.vec3),
    out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    out[i] = drag[i] + buoyancy[i]
