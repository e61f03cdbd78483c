"""Liquid-bridge cohesion (paper section 3.6, eq. 29): the toroidal bridge model, device functions called
by the DEM contact kernel and by the table build (:mod:`~warp_sphdem.kernels.solvers.cohesion_table`).

Model: the toroidal (circular-meridian) bridge of Lian, Thornton & Adams (1993, J. Colloid Interface Sci.
161, 138-147) for unequal spheres, as the paper adopts it from X. Sun & M. Sakai (2018, Chem. Eng. Sci.
182, 28-43). Sphere 1 at the origin, sphere 2 at D = R1 + R2 + s on the axis, one contact angle theta,
half-filling angles b1, b2 (the (T*) labels are this module's, not the papers' equation numbers):

  (T1) contact lines      P1 = R1 (cos b1, sin b1),  P2 = (D - R2 cos b2, R2 sin b2)
  (T2) meridian           circle of signed radius r (curvature k = 1/r) meeting both spheres at theta:
                          r [cos(b1+theta) + cos(b2+theta)] = s + R1 (1 - cos b1) + R2 (1 - cos b2)   (axial)
                          R1 sin b1 + r sin(b1+theta) = R2 sin b2 + r sin(b2+theta)                   (radial)
  (T3) neck radius        rho_in = R1 sin b1 - r [1 - sin(b1+theta)]
  (T4) Laplace pressure   dp = gamma (1/r - 1/rho_in) = p_gas - p_liquid (suction > 0 attracts)
  (T5) gorge force        F = dp pi rho_in^2 + 2 pi gamma rho_in  (paper eq. 29 without kappa)
  (T6) volume             V = pi int y^2 dx over the meridian minus the two spherical caps

For R1 = R2 these reduce to Lian et al.'s r = [s/2 + R(1 - cos b)] / cos(b + theta). Solved without
open-ended iteration: the radial condition gives b2 from b1 in closed form (:func:`_partner_angle`), V (T6)
is a 6-point Gauss-Legendre sum (:func:`toroidal_bridge`), and V(b1) = V takes a fixed count of secant
steps in ln b1 (:func:`filling_angle_solve`). Conventions: SI units, radians, float32; a gap < 0 (overlap)
counts as s = 0 (the bridge of touching spheres); bridges past the pendular range are held at the
half-filling angle ``BETA_MAX`` on the smaller sphere (the force saturates); the model only attracts (a
predicted push, from a convex bridge, is 0). Accuracy: validation/bridge-force/.
"""

import warp as wp

# largest half-filling angle on the smaller sphere (rad); beyond it the bridge is no longer pendular
BETA_MAX = wp.constant(1.0471975511965976)
BETA_MIN = wp.constant(1.0e-6)
SECANT_STEPS = 4


@wp.func
def rupture_distance(volume: float, contact_angle: float):
    """Rupture separation s_c = (1 + theta/2) V^(1/3) in m (Lian, Thornton & Adams 1993, eq. for the
    critical separation), ``volume`` in m^3, ``contact_angle`` in rad."""
    return (1.0 + 0.5 * contact_angle) * wp.cbrt(wp.max(volume, 0.0))


@wp.func
def within_rupture(gap: float, volume: float, contact_angle: float):
    """gap <= :func:`rupture_distance` (V, theta), tested as gap^3 <= (1 + theta/2)^3 V: no cube root on the
    DEM step's path, where every candidate pair in reach asks it every sub-step."""
    c = 1.0 + 0.5 * contact_angle
    return gap <= 0.0 or gap * gap * gap <= c * c * c * wp.max(volume, 0.0)


@wp.func
def laplace_pressure(surface_tension: float, meridional_curvature: float, azimuthal_curvature: float):
    """Young-Laplace suction dp = gamma (1/r - 1/rho) = p_gas - p_liquid in Pa (T4), curvatures in 1/m:
    meridional positive for a concave (waisted) bridge, azimuthal = cos(phi) / y at radius y."""
    return surface_tension * (meridional_curvature - azimuthal_curvature)


@wp.func
def bridge_section_force(laplace_dp: float, section_radius: float, surface_tension: float, inclination_cos: float):
    """Axial force through a section of the bridge, N (paper eq. 29 without kappa, T5):
    F = dp pi y^2 + 2 pi gamma y cos(phi); at the neck cos(phi) = 1 and y = rho_in."""
    return laplace_dp * wp.pi * section_radius * section_radius \
        + 2.0 * wp.pi * surface_tension * section_radius * inclination_cos


@wp.func
def _sin_ratio(t: float, h: float):
    # sin(t h) / sin(h), finite as h -> 0 (straight meridian)
    if wp.abs(h) < 1.0e-4:
        return t
    return wp.sin(t * h) / wp.sin(h)


@wp.func
def _partner_angle(cb1: float, sb1: float, rr: float, s: float):
    """(sin b2, cos b2) of the contact line on sphere 2 (radius rr, sphere 1 of radius 1, gap s) from the
    anti-homologous construction (radial condition of T2, independent of theta): the chord P1P2 makes equal
    angles with both sphere normals, so P2 is the anti-homologous point of P1 with respect to the external
    centre of similitude H of the spheres (HP1 . HP2 = (R2/R1) (|HO1|^2 - R1^2)), written in 1/h so that
    R1 = R2 is not singular."""
    d = 1.0 + rr + s
    x1 = cb1
    g = (1.0 - rr) / d  # 1/h, h = position of the external centre of similitude
    den = 1.0 - 2.0 * x1 * g + g * g
    mu = (1.0 - g * d) * (1.0 - g * g) / den
    p2x = (d - 2.0 * x1 + 2.0 * g - d * g * g) / den + mu * x1
    sb2 = mu * sb1 / rr
    cb2 = (d - p2x) / rr
    n = wp.sqrt(sb2 * sb2 + cb2 * cb2)
    return wp.vec2(sb2 / n, cb2 / n)


@wp.func
def _meridian_y(t: float, y1: float, chord: float, phi1: float, h: float):
    # radius of the meridian at parameter t in [0, 1] (tangent angle phi1 + 2 t h): chord from P1
    return y1 + chord * _sin_ratio(t, h) * wp.sin(phi1 + t * h)


@wp.func
def _gauss_pair(t: float, w: float, y1: float, chord: float, sp1: float, cp1: float, sh: float, ch: float,
                h: float):
    """w [y^2 cos(phi)](t) + w [y^2 cos(phi)](1 - t) for the meridian of (T2); one sin/cos pair serves both
    nodes through the angle-sum identities (the trig calls dominate the cost)."""
    st = wp.sin(t * h)
    ct = wp.cos(t * h)
    su = sh * ct - ch * st  # sin((1 - t) h)
    cu = ch * ct + sh * st
    inv = 1.0
    ra = t
    rb = 1.0 - t
    if wp.abs(h) >= 1.0e-4:
        inv = 1.0 / sh
        ra = st * inv
        rb = su * inv
    ya = y1 + chord * ra * (sp1 * ct + cp1 * st)
    yb = y1 + chord * rb * (sp1 * cu + cp1 * su)
    ca = cp1 * (ct * ct - st * st) - sp1 * 2.0 * st * ct  # cos(phi1 + 2 t h)
    cb = cp1 * (cu * cu - su * su) - sp1 * 2.0 * su * cu
    return w * (ya * ya * ca + yb * yb * cb)


@wp.func
def toroidal_bridge(beta1: float, rr: float, s: float, theta: float):
    """Toroidal bridge for half-filling angle ``beta1`` on sphere 1 (radius 1), sphere 2 of radius ``rr``,
    gap ``s`` >= 0 (in units of R1), contact angle ``theta``: returns (V / R1^3, F / (gamma R1), section
    radius / R1) from (T1)-(T6); the force is 0 where the neck pinches (section radius <= 0).

    The meridian is parametrised by its tangent angle phi in [phi1, phi2], phi1 = b1 + theta - pi/2,
    phi2 = pi/2 - b2 - theta, through chord formulas that stay finite as k -> 0 (straight meridian); V is
    6-point Gauss-Legendre in phi. The force is taken where the meridian has its extremum (the neck,
    T3-T5); for unequal spheres that can fall outside the bridge, and then the nearest contact line is
    used with the same law for an inclined section: F = 2 pi gamma y cos(phi) + pi y^2 dp,
    dp = gamma (k - cos(phi) / y), which equals (T5) at the neck (phi = 0)."""
    sb1 = wp.sin(beta1)
    cb1 = wp.cos(beta1)
    p2 = _partner_angle(cb1, sb1, rr, s)
    sb2 = p2[0]
    cb2 = p2[1]
    vs1 = sb1 * sb1 / (1.0 + cb1)  # 1 - cos b, without cancellation
    vs2 = sb2 * sb2 / (1.0 + cb2)
    length = s + vs1 + rr * vs2
    beta2 = wp.atan2(sb2, cb2)
    phi1 = beta1 + theta - 0.5 * wp.pi
    h = 0.5 * (wp.pi - 2.0 * theta - beta1 - beta2)  # half the meridian's turning angle
    cm = wp.cos(phi1 + h)  # = cos((b1 - b2)/2) > 0: chord direction
    chord = length / cm
    k = 2.0 * cm * wp.sin(h) / length  # meridional curvature (T2)
    stretch = 1.0  # (dphi/2) / sin(dphi/2): arc length over chord
    if wp.abs(h) >= 1.0e-4:
        stretch = h / wp.sin(h)
    y1 = sb1
    # 6-point Gauss-Legendre on t in [0, 1] of pi y^2 dx/dt, dx/dt = chord * stretch * cos(phi)
    a = 0.2386191860831969
    b = 0.6612093864662645
    c = 0.9324695142031521
    wa = 0.4679139345726910
    wb = 0.3607615730481386
    wc = 0.1713244923791704
    sp1 = wp.sin(phi1)
    cp1 = wp.cos(phi1)
    sh = wp.sin(h)
    ch = wp.cos(h)
    acc = _gauss_pair(0.5 - 0.5 * a, wa, y1, chord, sp1, cp1, sh, ch, h)
    acc += _gauss_pair(0.5 - 0.5 * b, wb, y1, chord, sp1, cp1, sh, ch, h)
    acc += _gauss_pair(0.5 - 0.5 * c, wc, y1, chord, sp1, cp1, sh, ch, h)
    v_region = wp.pi * 0.5 * acc * chord * stretch
    caps = wp.pi / 3.0 * (vs1 * vs1 * (2.0 + cb1) + rr * rr * rr * vs2 * vs2 * (2.0 + cb2))
    volume = v_region - caps
    # section where the meridian has its extremum (phi = 0), clamped into the bridge
    te = 0.0
    if wp.abs(h) > 1.0e-12:
        te = wp.clamp(-phi1 / (2.0 * h), 0.0, 1.0)
    elif phi1 < 0.0:
        te = 1.0
    ye = _meridian_y(te, y1, chord, phi1, h)
    force = 0.0
    if ye > 0.0:
        cphi = wp.cos(phi1 + 2.0 * te * h)
        dp = laplace_pressure(1.0, k, cphi / ye)
        force = bridge_section_force(dp, ye, 1.0, cphi)
    return wp.vec3(volume, force, ye)


@wp.func
def filling_angle_start(volume: float, rr: float, s: float):
    """Small-bridge asymptote for beta1 (units R1 = 1): V ~ pi s a^2 + pi a^4 / (2 R*), a = sin b1,
    R* = 2 rr / (1 + rr), solved for a^2 in the form without cancellation at s = 0."""
    rs = 2.0 * rr / (1.0 + rr)
    a2 = 2.0 * volume / (wp.pi * (s + wp.sqrt(s * s + 2.0 * volume / (wp.pi * rs))))
    return wp.asin(wp.min(wp.sqrt(a2), 0.99))


@wp.func
def filling_angle_solve(v: float, rr: float, s: float, theta: float, beta_cap: float, steps: int):
    """Toroid (T1)-(T6) of the bridge of volume ``v`` (units R1 = 1) between sphere 1 and a sphere of radius
    ``rr`` >= 1 at gap ``s`` >= 0, contact angle ``theta`` (rad): V(b1) = v solved in ln b1 by ``steps``
    secant steps after one asymptotic step, b1 held in [BETA_MIN, ``beta_cap``]. Returns
    :func:`toroidal_bridge` at the final b1 (V / R1^3, F / (gamma R1), section radius / R1)."""
    lnv = wp.log(v)
    lo = wp.log(BETA_MIN)
    hi = wp.log(beta_cap)
    # secant in ln(beta1) on ln V; the first step uses the asymptotic exponent V ~ b^p, p in [2, 4]
    u0 = wp.log(wp.clamp(filling_angle_start(v, rr, s), BETA_MIN, beta_cap))
    g0 = wp.log(wp.max(toroidal_bridge(wp.exp(u0), rr, s, theta)[0], 1.0e-30)) - lnv
    rs = 2.0 * rr / (1.0 + rr)
    q = s * s / (s * s + 2.0 * v / (wp.pi * rs))
    p = 4.0 - 2.0 * wp.sqrt(q)
    u1 = wp.clamp(u0 - g0 / p, lo, hi)
    res = toroidal_bridge(wp.exp(u1), rr, s, theta)
    g1 = wp.log(wp.max(res[0], 1.0e-30)) - lnv
    for _i in range(steps):
        slope = 1.0 / p
        dg = g1 - g0
        if wp.abs(dg) > 1.0e-12:
            slope = (u1 - u0) / dg
        # secant slope of ln b vs ln V lies in about [1/4, 1/2]; guard against flat or wrong-signed pairs
        slope = wp.clamp(slope, 0.05, 2.0)
        u0 = u1
        g0 = g1
        u1 = wp.clamp(u1 - g1 * slope, lo, hi)
        res = toroidal_bridge(wp.exp(u1), rr, s, theta)
        g1 = wp.log(wp.max(res[0], 1.0e-30)) - lnv
    return res


@wp.func
def liquid_bridge_force(r1: float, r2: float, gap: float, volume: float, contact_angle: float,
                        surface_tension: float):
    """Attractive bridge force magnitude in N (kappa not applied; the caller multiplies by kappa, paper
    eq. 29) between spheres of radii ``r1``, ``r2`` (m) at surface separation ``gap`` (m, <= 0 when they
    overlap: treated as 0), bridge liquid volume ``volume`` (m^3), contact angle (rad), surface tension
    (N/m). Toroidal model (T1)-(T6) solved per call (:func:`filling_angle_solve`); 0 past the rupture
    distance (Lian et al. 1993) or for no liquid. The DEM step uses the tabulated
    :func:`~warp_sphdem.kernels.solvers.cohesion_table.bridge_force_tabulated`, which falls back to this
    outside its table."""
    if volume <= 0.0 or r1 <= 0.0 or r2 <= 0.0 or surface_tension <= 0.0:
        return 0.0
    if not within_rupture(gap, volume, contact_angle):
        return 0.0
    # the force is symmetric in the spheres: solve on the smaller one (its filling angle is the larger)
    ra = wp.min(r1, r2)
    rr = wp.max(r1, r2) / ra
    s = wp.max(gap, 0.0) / ra
    v = volume / (ra * ra * ra)
    theta = wp.clamp(contact_angle, 0.0, 0.5 * wp.pi)
    res = filling_angle_solve(v, rr, s, theta, BETA_MAX, SECANT_STEPS)
    return wp.max(res[1], 0.0) * surface_tension * ra


@wp.func
def bridge_volume_from_water(water_content: float, r_a: float, r_b: float, density_solid: float,
                             density_water: float, n_bridges_a: int, n_bridges_b: int):
    """Liquid volume of the bridge between particles a and b, m^3, from the gravimetric water content w
    (kg water per kg solid): each particle holds V_w = w (rho_s / rho_w) (4/3) pi r^3 and contributes half
    of it, shared equally among its bridges (Shi & McCarthy 2008, Powder Technol. 184, 64-75):
    V_b = V_w,a / (2 n_a) + V_w,b / (2 n_b); n < 1 counts as 1 (a bridge that is forming)."""
    na = float(wp.max(n_bridges_a, 1))
    nb = float(wp.max(n_bridges_b, 1))
    scale = wp.max(water_content, 0.0) * density_solid / density_water * (4.0 / 3.0) * wp.pi
    return 0.5 * scale * (r_a * r_a * r_a / na + r_b * r_b * r_b / nb)
