"""SPH-DEM coupling through the interaction-force model (paper section 2, eq. 1-10, 20-21): device code.

One coupling pass per SPH step, in three kernels (each reads only what the previous completed):

1. ``porosity_at_fluid``: eps_j = 1 - sum_i V_s,i W(r_ij) at each water particle j (the solid volume
   fraction by kernel interpolation over the grains i, clamped to [eps_min, 1]) and the solid velocity
   (volume-weighted Shepard average). Near a solid wall the sum is completed with the grains' mirror
   images (the query point is reflected instead: same distances), so a packed bed keeps its porosity up
   to the wall; none across the floor outlet, which is open.
2. ``fluid_at_soil``: at each grain i, Shepard weights w_ij = V_j W(r_ij) over the water (V_j = m_j /
   (eps_j rho_f), the bulk volume a water particle stands for): the intrinsic fluid velocity v_f = v_bar /
   eps, the porosity, and grad P by a kernel-weighted least-squares fit; then the drag (eq. 21, closures
   in :mod:`~warp_sphdem.kernels.solvers.closures`) and the buoyancy -grad P V_s (eq. 20) times the
   saturation, clamp((S_i - s_0) / (s_1 - s_0), 0, 1) of the Shepard sum S_i = sum_j w_ij (1 inside the
   water, 1/2 at its surface, 0 above it).
3. ``reaction_on_fluid``: each water particle takes back f_j = -sum_i F_d,i w_ij / S_i. Since
   sum_j w_ij / S_i = 1 for every grain, the forces on water and soil are exactly opposite however the
   particles are arranged; the resistance of eq. 16 is gamma_j = -f_j / m_j, in a uniform bed the
   continuum gamma = K v_r of eq. 7.

The buoyancy has no separate reaction: in the unified equation the fluid feels -grad P on its volume
fraction only (the porosity carries it), so fluid and grains together feel -grad P per bulk volume.
"""

import warp as wp

from warp_sphdem.kernels.guard import Boundary, face_open, in_outlet
from warp_sphdem.kernels.neighbors import Grid, grid_query, grid_query_next
from warp_sphdem.kernels.solvers.closures import drag_coefficient_per_solid, inertial_coefficient, particle_drag
from warp_sphdem.kernels.solvers.isph.kernel import bspline_w, grad_w

# forward only (halves compile time); max_unroll 1 as in kernels.neighbors
wp.set_module_options({"enable_backward": False, "max_unroll": 1})


@wp.func
def sphere_volume(r: float):
    """V = 4/3 pi r^3 (m^3)."""
    return (4.0 / 3.0) * wp.pi * r * r * r


@wp.func
def mirror_point(b: Boundary, x: wp.vec3, reach: float, combo: int):
    """Reflection of x across the solid walls selected by the bits of ``combo`` (bit a: axis a's nearer
    face). Returns (point, valid): valid = 0 when a selected axis has no solid face within ``reach``."""
    y = x
    ok = int(1)
    for a in range(3):
        if (combo >> a) & 1 != 0:
            dlo = x[a] - b.lo[a]
            dhi = b.hi[a] - x[a]
            if dlo <= dhi:
                near_floor_outlet = a == 2 and in_outlet(b, x, 0.0)
                if dlo < reach and not face_open(b, 2 * a) and not near_floor_outlet:
                    y[a] = 2.0 * b.lo[a] - x[a]
                else:
                    ok = 0
            else:
                if dhi < reach and not face_open(b, 2 * a + 1):
                    y[a] = 2.0 * b.hi[a] - x[a]
                else:
                    ok = 0
    return y, ok


@wp.func
def solid_fraction(soil_grid: Grid, bnd: Boundary, xs: wp.array(dtype=wp.vec3), vs: wp.array(dtype=wp.vec3),
                   rs: wp.array(dtype=float), xj: wp.vec3, h: float):
    """sum_i V_s,i W(|x_j - x_i|, h) over the grains and their wall mirrors, and sum_i V_s,i W v_i."""
    reach = 2.0 * h
    support2 = reach * reach
    phi = float(0.0)
    vsum = wp.vec3(0.0, 0.0, 0.0)
    for combo in range(8):
        y = xj  # the point itself, then its mirror images across the walls within reach
        ok = int(1)
        if combo != 0:
            y, ok = mirror_point(bnd, xj, reach, combo)
        if ok != 0:
            q = grid_query(soil_grid, y)
            while True:
                q = grid_query_next(soil_grid, q)
                i = q.index
                if i < 0:
                    break
                d = xs[i] - y
                r2 = wp.dot(d, d)
                if r2 < support2:
                    w = sphere_volume(rs[i]) * bspline_w(wp.sqrt(r2), h)
                    phi += w
                    vsum += w * vs[i]
    return phi, vsum


@wp.kernel
def porosity_at_fluid(
    soil_grid: Grid,
    bnd: Boundary,
    xs: wp.array(dtype=wp.vec3),
    vs: wp.array(dtype=wp.vec3),
    rs: wp.array(dtype=float),
    xf: wp.array(dtype=wp.vec3),
    active_f: wp.array(dtype=wp.int32),
    h: float,
    eps_min: float,
    porosity: wp.array(dtype=float),
    solid_velocity: wp.array(dtype=wp.vec3),
):
    """eps_j = clamp(1 - sum_i V_s,i W(|x_j - x_i|, h), eps_min, 1) and the solid velocity at j (m/s).
    Retired water reads 1 and 0: it is out of the soil, and the value does not depend on when it left,
    so the frames of a resumed run equal an uninterrupted run's."""
    j = wp.tid()
    if active_f[j] == 0:
        porosity[j] = 1.0
        solid_velocity[j] = wp.vec3(0.0, 0.0, 0.0)
        return
    phi, vsum = solid_fraction(soil_grid, bnd, xs, vs, rs, xf[j], h)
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
    sat_lo: float  # Shepard sum at and below which a grain is dry (saturation 0)
    sat_hi: float  # Shepard sum at and above which a grain is submerged (saturation 1)
    dt: float  # s, the SPH step over which the drag is held


@wp.func
def saturation_from_shepard(s: float, lo: float, hi: float):
    """Saturation (0..1) of a grain from the water's Shepard sum S around it: S = 1 inside the water, about
    1/2 on its free surface (half the support is water), 0 above it. Linear ramp between lo and hi."""
    return wp.clamp((s - lo) / (hi - lo), 0.0, 1.0)


@wp.func
def drag_step_cap(rate: float, dt: float):
    """Factor (<= 1) on an explicit drag whose relaxation rate of the relative velocity (1/s) is ``rate``:
    1 while rate dt <= 1 (the drag is resolved and unchanged), else 1 / (rate dt), so that no step removes
    more relative momentum than there is (the explicit exchange would overshoot and oscillate for
    rate dt > 2, e.g. with the speed-dependent Ergun/Wen-Yu terms in a fast jet at the outlet). Applied
    to the force itself, so the capped force still acts equal and opposite on grain and water."""
    x = rate * dt
    if x <= 1.0:
        return 1.0
    return 1.0 / x


@wp.func
def pressure_gradient(mm: wp.mat44, mb: wp.vec4, gd: wp.vec3, gsum: wp.vec3, p0: float, s: float, inv_h: float):
    """grad P (Pa/m) at a grain from the water's sums: the kernel-weighted linear least-squares fit
    P(x) ~ a + G . (x - x_i) (normal equations ``mm`` a = ``mb`` in the basis [1, (x - x_i)/h]), exact for a
    linear field even where the support is cut; where the fit is singular, the difference form about the
    Shepard pressure p0 / s (zero for uniform P), normalised by the kernel sum s so that a half-covered
    grain sees the gradient, not half of it."""
    gp = wp.vec3(0.0, 0.0, 0.0)
    # the fit is well posed when the weighted point cloud spans 3-D; det(M) of a full support is
    # ~ s (m2 s)^3 with m2 ~ 0.3, a cut support keeps a fraction of it
    det = wp.determinant(mm)
    if det > 1.0e-4 * s * s * s * s:
        sol = wp.inverse(mm) * mb
        gp = wp.vec3(sol[1], sol[2], sol[3]) * inv_h
    else:
        gp = (gd - (p0 / s) * gsum) / s
    return gp


@wp.func
def grain_drag(prm: DragParams, e: float, s: float, vr: wp.vec3, ri: float, vol: float, mass: float, fixed: int):
    """Drag (N, eq. 21) on a grain of radius ri at porosity e, relative velocity vr = v_f - v_s, capped where
    the explicit exchange would overshoot within ``prm.dt`` (:func:`drag_step_cap`)."""
    ks = drag_coefficient_per_solid(e, wp.length(vr), prm.nu, 2.0 * ri, prm.alpha_c, prm.beta_c, prm.eps_switch)
    # relaxation rates of v_r: the water's, eps K / C_r (eq. 16, K = (1 - eps) K_s), and the grain's,
    # F_d / (m_s v_r) (none for a fixed grain). The water's is the continuum one for a grain inside the
    # water; a grain at the water's edge or among a few stray water particles (Shepard sum s < 1) hands its
    # whole drag to the water it sees (reaction_on_fluid normalises by s), a fraction s of a full support's
    # mass, so that water relaxes 1 / s faster: without the 1 / s, stray pore water in a flowing dilated bed
    # takes the drag of all the grains around it and throws them out of the bed
    rate = e * (1.0 - e) * ks / inertial_coefficient(e) / wp.clamp(s, 0.05, 1.0)
    if fixed == 0:
        rate += prm.rho_f * e * ks * vol / mass
    return particle_drag(e, vr, prm.nu, prm.rho_f, 2.0 * ri, vol, prm.alpha_c, prm.beta_c, prm.eps_switch) \
        * drag_step_cap(rate, prm.dt)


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
    ms: wp.array(dtype=float),
    active_s: wp.array(dtype=wp.int32),
    fixed_s: wp.array(dtype=wp.int32),
    prm: DragParams,
    drag: wp.array(dtype=wp.vec3),
    buoyancy: wp.array(dtype=wp.vec3),
    shepard: wp.array(dtype=float),
    saturation: wp.array(dtype=float),
    eps_s: wp.array(dtype=float),
    u_s: wp.array(dtype=wp.vec3),
):
    """Drag (N, eq. 21) and buoyancy (N, eq. 20) on each grain from the water around it."""
    i = wp.tid()
    drag[i] = wp.vec3(0.0, 0.0, 0.0)
    buoyancy[i] = wp.vec3(0.0, 0.0, 0.0)
    shepard[i] = 0.0
    if active_s[i] == 0:
        return
    xi = xs[i]
    h = prm.h
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    s = float(0.0)
    u = wp.vec3(0.0, 0.0, 0.0)
    e = float(0.0)
    gd = wp.vec3(0.0, 0.0, 0.0)  # sum V_j P_j grad W and sum V_j grad W: difference-form fallback
    gsum = wp.vec3(0.0, 0.0, 0.0)
    p0 = float(0.0)
    # linear least squares P(x) ~ a + G . (x - x_i): normal equations in the basis [1, (x - x_i)/h]
    mm = wp.mat44(0.0)
    mb = wp.vec4(0.0)
    q = grid_query(water_grid, xi)
    while True:
        q = grid_query_next(water_grid, q)
        j = q.index
        if j < 0:
            break
        if active_f[j] != 0:
            d = xf[j] - xi
            r2 = wp.dot(d, d)
            if r2 < support2:
                ej = eps_f[j]
                vj = mf[j] / (ej * prm.rho_f)
                w = vj * bspline_w(wp.sqrt(r2), h)
                pj = pf[j]
                s += w
                u += w * vf[j] / ej  # intrinsic velocity from the Darcy velocity v_bar = eps v
                e += w * ej
                p0 += w * pj
                gw = grad_w(-d, h)  # x_ij = x_i - x_j = -d
                gd += (vj * pj) * gw
                gsum += vj * gw
                basis = wp.vec4(1.0, d[0] * inv_h, d[1] * inv_h, d[2] * inv_h)
                mm += w * wp.outer(basis, basis)
                mb += (w * pj) * basis
    shepard[i] = s
    saturation[i] = saturation_from_shepard(s, prm.sat_lo, prm.sat_hi)
    if s <= 0.0:
        eps_s[i] = 1.0
        u_s[i] = wp.vec3(0.0, 0.0, 0.0)
        return
    u = u / s
    e = wp.clamp(e / s, prm.eps_min, 1.0)
    eps_s[i] = e
    u_s[i] = u
    gp = pressure_gradient(mm, mb, gd, gsum, p0, s, inv_h)
    ri = rs[i]
    vol = sphere_volume(ri)
    drag[i] = grain_drag(prm, e, s, u - vs[i], ri, vol, ms[i], fixed_s[i])
    # buoyancy on the submerged part only (saturation: 1 inside the water, 0 above it): a grain at the
    # fringe of the water's support sees a few particles of the surface layer, whose least-squares fit is
    # ill-posed and would throw dry grains above the water table
    buoyancy[i] = -gp * vol * saturation[i]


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
    """f_j = -sum_i F_d,i V_j W_ij / S_i (N) and gamma_j = -f_j / m_j (m/s^2, eq. 16's resistance)."""
    j = wp.tid()
    force_on_fluid[j] = wp.vec3(0.0, 0.0, 0.0)
    resistance[j] = wp.vec3(0.0, 0.0, 0.0)
    if active_f[j] == 0:
        return
    xj = xf[j]
    support2 = 4.0 * h * h
    vj = mf[j] / (eps_f[j] * rho_f)
    f = wp.vec3(0.0, 0.0, 0.0)
    q = grid_query(soil_grid, xj)
    while True:
        q = grid_query_next(soil_grid, q)
        i = q.index
        if i < 0:
            break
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
    """The soil's external force (N) for the DEM integrator: drag + buoyancy."""
    i = wp.tid()
    out[i] = drag[i] + buoyancy[i]
