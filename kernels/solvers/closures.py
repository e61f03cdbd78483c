"""Fluid-solid interaction closures (device functions), paper section 3.1 eq. 3-10 and 3.4 eq. 21.

All drag laws are written as a momentum-exchange coefficient ``K`` (1/s) such that the resistance on the
fluid per unit fluid mass is ``gamma = K v_r`` with ``v_r = v_f - v_s`` (intrinsic velocities). The force
on the solid per unit bed (mixture) volume is then ``rho_f eps K v_r``, and on one soil particle of volume
``V_s``: ``F_d = rho_f eps K v_r V_s / (1 - eps)`` (eq. 21, with the fluid density written out: the paper's
eq. 21 as printed has units of acceleration). Writing ``K`` rather than a drag coefficient keeps every law
finite as ``|v_r| -> 0`` and ``Re -> 0``.

This module is the only place the laws are written. The functions the host also evaluates in double
precision (Ergun's coefficients, the inertial coefficient, the Schiller-Naumann ``C_d``) are generic in
their float type; the solver instantiates them in float32, :mod:`warp_sphdem.solvers.closures` launches
the ``eval_*`` kernels below for metrics, time-step limits and tests.
"""

from typing import Any

import warp as wp


@wp.func
def inertial_coefficient(eps: Any):
    """C_r(eps) = 1 + 0.34 (1 - eps) / eps, the virtual-mass coefficient (paper eq. 3, after Akbari)."""
    one = type(eps)(1.0)
    return one + type(eps)(0.34) * (one - eps) / eps


@wp.func
def ergun_a_per_solid(eps: Any, nu: Any, d: Any, alpha_c: Any):
    """a(eps) / (1 - eps) of paper eq. 5, a = alpha_c nu (1-eps)^2 / (eps^3 d^2) (1/s)."""
    e3 = eps * eps * eps
    return alpha_c * nu * (type(eps)(1.0) - eps) / (e3 * d * d)


@wp.func
def ergun_b_per_solid(eps: Any, d: Any, beta_c: Any):
    """b(eps) / (1 - eps) of paper eq. 6, b = beta_c (1-eps) / (eps^3 d) (1/m)."""
    e3 = eps * eps * eps
    return beta_c / (e3 * d)


@wp.func
def ergun_coefficient_per_solid(eps: Any, speed: Any, nu: Any, d: Any, alpha_c: Any, beta_c: Any):
    """Ergun resistance for eps < 0.8 (paper eq. 5-7), divided by the solid fraction (1 - eps):
    gamma = a eps v_r + b eps^2 v_r |v_r|, so K = a(eps) eps + b(eps) eps^2 |v_r|. With alpha_c = 150,
    beta_c = 1.75 the pressure gradient of a fixed bed at superficial velocity U = eps v_r is Ergun's (1952)
    equation. Returned as K / (1 - eps), finite for every eps in (0, 1]."""
    a_s = ergun_a_per_solid(eps, nu, d, alpha_c)
    b_s = ergun_b_per_solid(eps, d, beta_c)
    return a_s * eps + b_s * eps * eps * speed


@wp.func
def cd_times_speed(eps: Any, speed: Any, nu: Any, d: Any):
    """C_d |v_r| with the Schiller-Naumann drag coefficient of paper eq. 8-10:
    C_d = 24 (1 + 0.15 Re^0.687) / Re for Re <= 1000, C_d = 0.43 above (eq. 9), Re = eps |v_r| d / nu
    (eq. 10). Written as 24 nu (1 + 0.15 Re^0.687) / (eps d) so that it stays finite at Re = 0."""
    re = eps * speed * d / nu
    if re <= type(eps)(1000.0):
        return type(eps)(24.0) * nu * (type(eps)(1.0) + type(eps)(0.15) * wp.pow(re, type(eps)(0.687))) / (eps * d)
    return type(eps)(0.43) * speed


@wp.func
def wen_yu_coefficient_per_solid(eps: float, speed: float, nu: float, d: float):
    """Wen and Yu (1966) for eps >= 0.8, in the form of Gidaspow (1994, Multiphase Flow and Fluidization,
    eq. 5.46): beta = 3/4 C_d eps (1-eps) rho_f |v_r| eps^-2.65 / d per bed volume. Per unit fluid mass
    (beta / (eps rho_f)): K = c(eps) |v_r| with c(eps) = 3/4 C_d (1-eps) eps^-2.65 / d, the paper's eq. 7
    term c(eps) v_r |v_r| whose c the paper leaves out. For one sphere (eps -> 1) the force on the particle,
    rho_f eps K v_r V_s/(1-eps), tends to the standard pi d^2/8 rho_f C_d |v_r| v_r.
    Returned as K / (1 - eps)."""
    return 0.75 * cd_times_speed(eps, speed, nu, d) * wp.pow(eps, -2.65) / d


@wp.func
def drag_coefficient_per_solid(eps: float, speed: float, nu: float, d: float, alpha_c: float, beta_c: float,
                               eps_switch: float):
    """K / (1 - eps) (1/s): Ergun below eps_switch = 0.8, Wen-Yu above, blended by the arctan switch of
    Huilin and Gidaspow (2003, Chem. Eng. Sci. 58, 1197) so that the law is continuous in eps:
    phi = 1/2 + atan(262.5 (eps - eps_switch)) / pi, K = (1 - phi) K_Ergun + phi K_WenYu."""
    phi = 0.5 + wp.atan(262.5 * (eps - eps_switch)) / wp.pi
    k_e = ergun_coefficient_per_solid(eps, speed, nu, d, alpha_c, beta_c)
    k_w = wen_yu_coefficient_per_solid(eps, speed, nu, d)
    return (1.0 - phi) * k_e + phi * k_w


@wp.func
def drag_coefficient(eps: float, speed: float, nu: float, d: float, alpha_c: float, beta_c: float,
                     eps_switch: float):
    """Momentum-exchange coefficient K (1/s): fluid resistance per unit fluid mass is K v_r (eq. 7)."""
    return (1.0 - eps) * drag_coefficient_per_solid(eps, speed, nu, d, alpha_c, beta_c, eps_switch)


@wp.func
def particle_drag(eps: float, v_rel: wp.vec3, nu: float, rho_f: float, d: float, volume: float,
                  alpha_c: float, beta_c: float, eps_switch: float):
    """Drag on one soil particle (N), paper eq. 21: F_d = rho_f eps K v_r V_s / (1 - eps), v_r = v_f - v_s."""
    ks = drag_coefficient_per_solid(eps, wp.length(v_rel), nu, d, alpha_c, beta_c, eps_switch)
    return v_rel * (rho_f * eps * ks * volume)


# ---- host evaluation (warp_sphdem.solvers.closures) ------------------------------------------------------
@wp.kernel
def eval_drag_coefficient(eps: wp.array(dtype=float), speed: wp.array(dtype=float), nu: float, d: float,
                          alpha_c: float, beta_c: float, eps_switch: float, out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = drag_coefficient(eps[i], speed[i], nu, d, alpha_c, beta_c, eps_switch)


@wp.kernel
def eval_inertial_coefficient(eps: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = inertial_coefficient(eps[i])


@wp.kernel
def eval_ergun_a_per_solid(eps: wp.array(dtype=wp.float64), nu: wp.float64, d: wp.float64, alpha_c: wp.float64,
                           out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = ergun_a_per_solid(eps[i], nu, d, alpha_c)


@wp.kernel
def eval_ergun_b_per_solid(eps: wp.array(dtype=wp.float64), d: wp.float64, beta_c: wp.float64,
                           out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = ergun_b_per_solid(eps[i], d, beta_c)


@wp.kernel
def eval_cd_times_speed(eps: wp.array(dtype=wp.float64), speed: wp.array(dtype=wp.float64), nu: wp.float64,
                        d: wp.float64, out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = cd_times_speed(eps[i], speed[i], nu, d)
