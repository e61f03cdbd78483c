"""SPH smoothing kernel and the discrete operators of the paper's section 3.2 (device code).

Kernel: the cubic B-spline (Monaghan & Lattanzio 1985) in 3-D,

    W(r, h) = 1 / (pi h^3) * { 1 - 1.5 q^2 + 0.75 q^3   (0 <= q < 1)
                             { 0.25 (2 - q)^3           (1 <= q < 2),     q = r / h,

with support radius 2 h. The paper's convention is an influence radius of 2.4 times the initial particle
spacing d ("smoothing length 2.4 d"), so here the kernel support radius is ``r_e = 2.4 d`` and the
B-spline parameter is ``h = r_e / 2 = 1.2 d``. Every function below takes ``h`` (m) in that sense.

Sign conventions: ``x_ij = x_i - x_j`` and ``grad_w`` is the gradient with respect to x_i, which points
from i towards j (dW/dr < 0). With these, eq. 12-14 read as below; the paper writes r_ij and grad W
without fixing the sign, and this choice is the one for which eq. 14 is a Laplacian (positive at a minimum).

The porosity closures of eq. 3 and 4 sit here too, so that every stage evaluates them the same way.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: halves compile time

PI = wp.constant(3.14159265358979)


@wp.func
def bspline_w(r: float, h: float):
    """Cubic B-spline W(r, h) in 1/m^3 (Monaghan & Lattanzio 1985; paper section 3.2, support 2 h = 2.4 d)."""
    q = r / h
    s = 1.0 / (PI * h * h * h)
    if q < 1.0:
        return s * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    if q < 2.0:
        t = 2.0 - q
        return s * 0.25 * t * t * t
    return 0.0


@wp.func
def bspline_dwdr(r: float, h: float):
    """dW/dr of the cubic B-spline in 1/m^4 (<= 0)."""
    q = r / h
    s = 1.0 / (PI * h * h * h * h)
    if q < 1.0:
        return s * (-3.0 * q + 2.25 * q * q)
    if q < 2.0:
        t = 2.0 - q
        return -s * 0.75 * t * t
    return 0.0


@wp.func
def grad_w(xij: wp.vec3, h: float):
    """grad_i W(|x_ij|, h) in 1/m^4 for x_ij = x_i - x_j; zero at r = 0."""
    r = wp.length(xij)
    if r < 1.0e-12 * h:
        return wp.vec3(0.0, 0.0, 0.0)
    return xij * (bspline_dwdr(r, h) / r)


@wp.func
def divergence_pair(vi: wp.vec3, vj: wp.vec3, mj: float, rho_i: float, gw: wp.vec3):
    """One neighbour's share of <div v_i> (1/s), paper eq. 12 written in difference form,
    (1/rho_i) m_j (v_j - v_i) . grad_i W. With a full kernel support it equals the symmetric form
    rho_i m_j (v_i/rho_i^2 + v_j/rho_j^2) . grad_i W of eq. 12 to first order, and unlike it it is zero
    for a uniform field where the support is truncated (walls carrying the fluid's velocity)."""
    return mj / rho_i * wp.dot(vj - vi, gw)


@wp.func
def gradient_pair(pi: float, pj: float, mj: float, rho_i: float, rho_j: float, gw: wp.vec3):
    """One neighbour's share of <grad P_i> (Pa/m), paper eq. 13:
    rho_i m_j (P_i/rho_i^2 + P_j/rho_j^2) grad_i W (symmetric form: pairwise momentum conservation)."""
    return gw * (rho_i * mj * (pi / (rho_i * rho_i) + pj / (rho_j * rho_j)))


@wp.func
def gradient_difference_pair(pi: float, pj: float, vol_j: float, gw: wp.vec3):
    """One neighbour's share of the difference-form gradient sum_j V_j (P_j - P_i) grad_i W (Pa/m), the
    form the kernel gradient correction renormalises (Bonet & Lok 1999, Comput. Methods Appl. Mech. Eng.
    180:97, eq. 17-18); V_j = m_j / rho_j (m^3)."""
    return gw * (vol_j * (pj - pi))


@wp.func
def correction_moment_pair(xij: wp.vec3, vol_j: float, gw: wp.vec3):
    """One neighbour's share of B_i = sum_j V_j (x_j - x_i) (x) grad_i W (dimensionless), the first-moment
    matrix of Bonet & Lok (1999) eq. 18; B_i = I for a full, uniform support."""
    return wp.outer(-xij, gw) * vol_j


@wp.func
def corrected_gradient(b: wp.mat33, raw: wp.vec3, det_min: float):
    """B_i^-T raw: the first-order consistent gradient (Bonet & Lok 1999; in ISPH Lind et al. 2012,
    J. Comput. Phys. 231:1499, and Khayyer & Gotoh 2011). It is exact for a linear field also where the
    support is truncated (free surface), so a surface particle at P = 0 is held up by the full rho g.
    Where B_i is near singular (det < det_min: a splash particle with a few neighbours in a line or a
    plane) the raw sum is returned."""
    if wp.determinant(b) < det_min:
        return raw
    return wp.inverse(wp.transpose(b)) * raw


@wp.func
def laplacian_coefficient(xij: wp.vec3, mj: float, rho_i: float, rho_j: float, h: float, eta2: float):
    """c_ij of paper eq. 14, <lap phi_i> = sum_j c_ij (phi_i - phi_j), in 1/m^2 per unit of phi:
    c_ij = m_j (rho_i + rho_j)/(rho_i rho_j) (x_ij . grad_i W)/(r^2 + eta^2) <= 0, eta^2 = 1e-4 (h_p/2)^2
    with h_p the paper's smoothing length 2.4 d (the guard against r -> 0)."""
    gw = grad_w(xij, h)
    return mj * (rho_i + rho_j) / (rho_i * rho_j) * wp.dot(xij, gw) / (wp.dot(xij, xij) + eta2)


@wp.func
def inertial_coefficient(eps: float):
    """C_r(eps) = 1 + 0.34 (1 - eps)/eps, paper eq. 3 (virtual-mass inertia in a porous medium)."""
    return 1.0 + 0.34 * (1.0 - eps) / eps


@wp.func
def effective_viscosity(nu_w: float, nu_t: float, eps: float):
    """nu_E(eps) = (nu_w + nu_T)/eps in m^2/s, paper eq. 4."""
    return (nu_w + nu_t) / eps


@wp.func
def smagorinsky_viscosity(grad_v: wp.mat33, cs: float, delta: float):
    """Smagorinsky (1963) eddy viscosity nu_T = (C_s Delta)^2 sqrt(2 S:S) in m^2/s, S the strain rate
    (symmetric part of grad v, 1/s); Delta the filter width (the particle spacing d, m)."""
    s = 0.5 * (grad_v + wp.transpose(grad_v))
    ss = float(0.0)
    for a in range(3):
        for b in range(3):
            ss += s[a, b] * s[a, b]
    l = cs * delta
    return l * l * wp.sqrt(2.0 * ss)


@wp.struct
class SphParams:
    """Constants of one water phase shared by every stage (SI units)."""
    n_fluid: int  # water particles; indices >= n_fluid of the packed arrays are wall/dummy particles
    h: float  # m, B-spline parameter (support radius 2 h = 2.4 d)
    radius: float  # m, kernel support radius 2.4 d
    eta2: float  # m^2, eq. 14 guard 1e-4 (2.4 d / 2)^2
    rho_f: float  # kg/m^3, water density
    density_scale: float  # 1/(d^3 sum_lattice W): makes sum_j m_j W_ij = rho_f on the initial lattice
    wall_mass: float  # kg, rho_f d^3 per wall/dummy particle in clear water; eps_i rho_f d^3 as seen by a
    # particle i of porosity eps_i (:func:`wall_mass_seen`)
    mass_ref: float  # kg, mass of a clear-water particle: the PPE's row i is scaled by m_i / mass_ref
    nu_w: float  # m^2/s, kinematic viscosity of water
    smagorinsky: float  # C_s
    delta: float  # m, Smagorinsky filter width (= d)
    turbulence: int  # 1: add nu_T to nu_E (eq. 4)
    fs_threshold: float  # number-density ratio below which a particle is free surface
    relaxation: float  # alpha of eq. 19
    gradient_correction: int  # 1: grad P by corrected_gradient, 0: plain eq. 13
    correction_det_min: float  # det B_i below which the correction is skipped
    gravity: wp.vec3  # m/s^2


@wp.func
def wall_mass_seen(wall_mass: float, eps_i: float):
    """Mass (kg) of a wall/dummy particle as seen by water particle i of porosity eps_i: eps_i rho_f d^3.

    The wall particles extend the water seen by i across the wall (they complete its kernel support), so
    they must carry i's apparent density eps_i rho_f (eq. 2), with volume d^3 on their lattice of spacing
    d. With the clear-water mass rho_f d^3 a particle in a bed next to a wall sums a density above
    eps rho_f (read as compression by the relaxation of eq. 19) and its wall Laplacian and pressure terms
    are weighted by 1/eps too much."""
    return wall_mass * eps_i


@wp.func
def wall_pressure_offset(xi: wp.vec3, xw: wp.vec3, nw: wp.vec3, vstar_i: wp.vec3, g: wp.vec3, rho_f: float,
                         dt: float, separate: int, eps_i: float):
    """P_w - P_i (Pa) seen by fluid particle i at the wall/dummy particle w: the dummy-particle pressure
    mirror (Asai et al. 2012, hydrostatic extrapolation of Adami et al. 2012 eq. 27 with a resting wall).

    Along the wall (tangential offset) the pressure varies hydrostatically, rho_f g_t . dx; across it the
    Neumann condition of the projection, dP/dn = rho_f (v*_i . n)/dt (Cummins & Rudman 1999, J. Comput.
    Phys. 152:584), removes the normal velocity (n points out of the water into the wall). At rest
    v* = g dt and the offset is rho_f g . dx: the hydrostatic mirror.

    The condition is linear for particles inside the water (``separate = 0``): clipping it to approach
    only (v* . n > 0) there leaves a wall-normal mode that the projection does not see (the column can lift
    off the floor), and that mode grows by ~7 % per step whatever dt (measured in the hydrostatic tank).
    A free-surface particle (``separate = 1``, P = 0) is resisted only when approaching, so the water
    surface can leave a wall (no sticking) where the pressure has dropped to zero.

    In a porous region (porosity ``eps_i`` of particle i) the corrector is v_bar = v* - eps dt/(C_r rho_f)
    grad P (eq. 17), so the Neumann gradient that cancels v_bar*.n is C_r rho_f (v*.n)/(eps dt); at rest
    v* = eps dt g / C_r (eq. 16) and the offset is again the hydrostatic rho_f g . dx through the bed
    (without the factor C_r/eps the floor would carry only eps/C_r of the column's weight).

    With ``water.wall_pressure = "extrapolated"`` this is the term rho_f (g - a_w) . r_wf of Adami, Hu &
    Adams (2012) eq. 27, taken from each water particle f around w (``ppe.wall_pressure_extrapolate``).
    """
    dx = xw - xi
    gt = g - nw * wp.dot(g, nw)
    vn = wp.dot(vstar_i, nw)
    if separate != 0:
        vn = wp.max(vn, 0.0)
    return rho_f * (wp.dot(gt, dx) + inertial_coefficient(eps_i) / eps_i * vn / dt * wp.dot(nw, dx))
