"""DEM contact laws (device code): paper section 3.4-3.5, eq. 23-28, one pair (or particle-wall) at a time.

Normal: linear spring and dashpot, F_n = k delta + eta v_n (eq. 24), with eta from the restitution e
(eq. 26, on the pair's effective mass). Tangential: the Cundall & Strack (1979) spring-dashpot with a
Coulomb cap mu F_n (eq. 25), its history projected onto the current tangent plane each step (Luding
2008). Rolling: the Fukumoto et al. moment lambda sqrt(L (2 r - L)) |F_n| (eq. 28), applied by the
integrator against the spin. The saturation scale of the bridge force (section 5.2) sits here too.
Each law is a function of the pair's numbers only, so the two threads of a pair
(:mod:`~warp_sphdem.kernels.solvers.dem.contact`) evaluate exact negations of each other.
"""

import warp as wp

# forward only: no adjoints are needed, and they triple the CPU compile time
wp.set_module_options({"enable_backward": False})


@wp.struct
class ContactParams:
    k_n: float  # N/m, normal spring (eq. 24)
    kt_ratio: float  # k_t / k_n
    ln_e: float  # ln of the particle-particle restitution (eq. 26)
    ln_e_wall: float  # ln of the wall restitution
    mu: float  # particle-particle Coulomb coefficient (eq. 25)
    mu_wall: float  # box walls
    rolling: float  # Fukumoto lambda (eq. 28); 0 switches rolling friction off
    capacity: int  # neighbour-list entries per particle
    cohesion: int  # 1: liquid bridges (eq. 29)
    kappa: float  # eq. 29 conversion factor
    water_content: float  # kg water / kg solids
    density_ratio: float  # rho_s / rho_w
    contact_angle: float  # rad
    surface_tension: float  # N/m
    saturated_factor: float  # cohesion of saturated soil relative to dry-unsaturated (section 5.2)
    bridge_search: float  # m, largest rupture distance: gaps beyond it never hold a bridge


@wp.func
def damping_coefficient(ln_e: float, k: float, m_eff: float):
    """Normal dashpot eta (paper eq. 26) in N s/m that gives restitution e = exp(ln_e) to a linear
    spring k with the pair's effective mass m_eff = m_i m_j / (m_i + m_j) (m_i against a wall).

    eta = -2 ln(e) sqrt(k m_eff / (ln^2 e + pi^2)). The paper prints 2 m_i m_j / (m_i + m_j) under the
    root, which is the particle mass of an equal pair; with that the restitution of a pair would not be
    e, so the effective mass is used (the form of Tsuji et al. 1992 / Cundall & Strack 1979)."""
    return -2.0 * ln_e * wp.sqrt(k * m_eff / (ln_e * ln_e + wp.pi * wp.pi))


@wp.func
def effective_mass(m_i: float, m_j: float):
    """m_i m_j / (m_i + m_j) in kg; a non-positive m_j marks an immovable partner (wall, fixed particle)."""
    if m_j <= 0.0:
        return m_i
    return m_i * m_j / (m_i + m_j)


@wp.func
def normal_force(k: float, eta: float, overlap: float, vn: float):
    """Signed normal force magnitude in N, positive repulsive (paper eq. 24): k delta + eta v_n, with v_n
    the approach speed (m/s). Slightly tensile at the end of a damped contact: that is what makes eq. 26
    exact; the friction and rolling laws use only its compressive part."""
    return k * overlap + eta * vn


@wp.func
def onset_approach_speed(vn: float, overlap: float, dt: float, new_contact: int):
    """Approach speed (m/s) for the dashpot. In the first step of a contact only the part of the step
    spent overlapping counts (at most overlap / dt): the contact began inside the step, and charging the
    whole step's dashpot impulse biases the restitution by O(zeta omega dt)."""
    if new_contact != 0 and vn > 0.0 and vn * dt > overlap:
        return overlap / dt
    return vn


@wp.func
def rotate_history(xi: wp.vec3, n: wp.vec3):
    """Project the stored tangential displacement (m) onto the current tangent plane (normal n) keeping
    its length, so a rotating contact keeps its spring (Luding 2008, Granular Matter 10:235, sec. 2.2)."""
    l0 = wp.length(xi)
    t = xi - n * wp.dot(n, xi)
    l1 = wp.length(t)
    if l1 > 0.0:
        return t * (l0 / l1)
    return wp.vec3(0.0)


@wp.func
def tangential_spring(xi: wp.vec3, vt: wp.vec3, kt: float, etat: float, fn: float, mu: float, dt: float):
    """Cundall & Strack (1979, Geotechnique 29:47) tangential spring-dashpot with Coulomb cap (the
    standard form of paper eq. 25). ``xi`` is the rotated history (m), ``vt`` the tangential slip velocity
    of this particle relative to the partner at the contact (m/s), ``fn`` >= 0 the normal force (N).

    Returns (force on this particle in N, updated history in m). While |F_t| > mu F_n the contact slides:
    the force is capped and the spring is reset to the length that gives exactly the capped force."""
    xi1 = xi + vt * dt
    f = -kt * xi1 - etat * vt
    cap = mu * fn
    fl = wp.length(f)
    if fl > cap:
        if fl > 0.0:
            f = f * (cap / fl)
        else:
            f = wp.vec3(0.0)
        if kt > 0.0:
            xi1 = -(f + etat * vt) / kt
        else:
            xi1 = wp.vec3(0.0)
    return f, xi1


@wp.func
def rolling_moment(rolling: float, radius: float, cap_height: float, fn: float):
    """Magnitude (N m) of the Fukumoto et al. rolling resistance (paper eq. 28): lambda sqrt(L (2 r - L))
    |F_n|, with L the overlap cap height of this particle; it acts against the particle's spin and is
    applied by the integrator so that it can stop the spin but never reverse it."""
    L = wp.min(wp.max(cap_height, 0.0), radius)
    return rolling * wp.sqrt(L * (2.0 * radius - L)) * wp.max(fn, 0.0)


@wp.func
def saturation_factor(saturation: float, saturated_factor: float):
    """Cohesion scale of a particle (dimensionless): 1 when unsaturated, ``saturated_factor`` when
    saturated, linear in between (paper section 5.2: smaller cohesion below the water table)."""
    return 1.0 - saturation * (1.0 - saturated_factor)
