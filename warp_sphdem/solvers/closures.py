"""Host access to the interaction closures of :mod:`warp_sphdem.kernels.solvers.closures`.

Each function launches the device function the solver uses (on the CPU device by default): the drag law
K in float32 as the solver evaluates it, Ergun's coefficients, the inertial coefficient and the
Schiller-Naumann C_d in float64 (the same generic device functions), so that metrics, the coupling's
time-step limit and tests read the one law while tests check it against independent formulas.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import closures as ck

__all__ = ["drag_coefficient", "inertial_coefficient", "ergun_per_solid", "ergun_coefficients", "ergun_flux",
           "particle_drag_force", "terminal_velocity", "schiller_naumann_terminal_velocity"]


def _launch(kernel, arrays, params, device, dtype=float):
    """``kernel`` over the broadcast of ``arrays`` (then ``params``, then the output), as float64 numpy."""
    shape = np.broadcast(*arrays).shape
    np_dtype = np.float64 if dtype is wp.float64 else np.float32
    flat = [np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np_dtype).ravel() for a in arrays]
    n = max(flat[0].size, 1)
    dev_in = [wp.array(f if f.size else np.zeros(1, np_dtype), dtype=dtype, device=device) for f in flat]
    out = wp.zeros(n, dtype=dtype, device=device)
    wp.launch(kernel, dim=n, inputs=[*dev_in, *[dtype(p) for p in params], out], device=device)
    return out.numpy()[: flat[0].size].reshape(shape).astype(np.float64)


def drag_coefficient(eps, speed, *, nu=1.0e-6, d=0.003, alpha_c=150.0, beta_c=1.75, eps_switch=0.8,
                     device="cpu"):
    """Momentum-exchange coefficient K (1/s): the fluid's resistance per unit mass is K (v_f - v_s)."""
    return _launch(ck.eval_drag_coefficient, [np.asarray(eps), np.asarray(speed)],
                   [nu, d, alpha_c, beta_c, eps_switch], device)


def inertial_coefficient(eps, *, device="cpu"):
    """C_r(eps) of paper eq. 3 (float64)."""
    return _launch(ck.eval_inertial_coefficient, [np.asarray(eps)], [], device, wp.float64)


def ergun_per_solid(eps, *, nu, d, alpha_c=150.0, beta_c=1.75, device="cpu"):
    """(a / (1 - eps) in 1/s, b / (1 - eps) in 1/m) of paper eq. 5-6 (float64): the Ergun part of the drag
    law is K = (1 - eps) (a_s eps + b_s eps^2 |v_r|)."""
    e = np.asarray(eps)
    a_s = _launch(ck.eval_ergun_a_per_solid, [e], [nu, d, alpha_c], device, wp.float64)
    b_s = _launch(ck.eval_ergun_b_per_solid, [e], [d, beta_c], device, wp.float64)
    return a_s, b_s


def ergun_coefficients(eps: float, d: float, rho: float, nu: float, alpha=150.0, beta=1.75, device="cpu"):
    """(A, B) of Ergun (1952): gradient = A U + B U^2 (Pa/m, U superficial velocity m/s), with
    A = alpha mu (1-eps)^2 / (eps^3 d^2), B = beta rho (1-eps) / (eps^3 d): the drag law's rho_f K v_r at
    rest (eq. 1) with v_r = U / eps, i.e. A = rho_f (1 - eps) a_s and B = rho_f (1 - eps) b_s."""
    a_s, b_s = ergun_per_solid(float(eps), nu=nu, d=d, alpha_c=alpha, beta_c=beta, device=device)
    return float(rho * (1.0 - eps) * a_s), float(rho * (1.0 - eps) * b_s)


def ergun_flux(gradient: float, eps: float, d: float, rho: float, nu: float, alpha=150.0, beta=1.75,
               device="cpu") -> float:
    """Superficial velocity U (m/s) of Ergun (1952) for a driving gradient (Pa/m), the root of
    gradient = A U + B U^2 (:func:`ergun_coefficients`)."""
    if gradient <= 0.0:
        return 0.0
    a, b = ergun_coefficients(eps, d, rho, nu, alpha, beta, device)
    return 2.0 * gradient / (a + math.sqrt(a * a + 4.0 * b * gradient))  # no cancellation at small B


def particle_drag_force(eps, speed, *, nu=1.0e-6, rho_f=1000.0, d=0.003, **kw):
    """Drag magnitude on one sphere of diameter d (N) at porosity eps and relative speed (m/s), eq. 21."""
    eps = np.asarray(eps, dtype=np.float64)
    k = drag_coefficient(eps, speed, nu=nu, d=d, **kw)
    vol = math.pi * d ** 3 / 6.0
    with np.errstate(divide="ignore", invalid="ignore"):
        per_solid = np.where(eps < 1.0, k / (1.0 - eps), np.nan)
    return rho_f * eps * per_solid * vol * np.asarray(speed)


def _bisect(f, lo, hi, iters=200):
    flo = f(lo)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _bracket_root(f, speeds):
    """Bisection of an increasing f (vectorised over speeds) from the first sign change on the grid."""
    vals = f(speeds)
    k = int(np.argmax(vals > 0))
    lo, hi = speeds[max(k - 1, 0)], speeds[k]
    return _bisect(lambda v: float(f(np.asarray(v))), lo, hi, 40)


def terminal_velocity(eps, *, d=0.003, rho_s=2600.0, rho_f=1000.0, nu=1.0e-6, g=9.81, **law):
    """Settling speed (m/s) at which the buoyant weight equals the solver's own drag law (the device
    function, blend included) at porosity eps: the reference of the settling-sphere scene."""
    w = (rho_s - rho_f) * math.pi * d ** 3 / 6.0 * g
    return _bracket_root(lambda v: particle_drag_force(np.full_like(v, eps, dtype=np.float64), v, nu=nu,
                                                       rho_f=rho_f, d=d, **law) - w,
                         np.geomspace(1e-6, 50.0, 4001))


def schiller_naumann_terminal_velocity(*, d=0.003, rho_s=2600.0, rho_f=1000.0, nu=1.0e-6, g=9.81, device="cpu"):
    """Terminal velocity of one sphere in an unbounded fluid (eps = 1): pi d^2 / 8 rho_f C_d v^2 equal to
    the buoyant weight, C_d of paper eq. 8-10 (the device function, float64)."""
    w = (rho_s - rho_f) * math.pi * d ** 3 / 6.0 * g

    def excess(v):
        cd_v = _launch(ck.eval_cd_times_speed, [np.ones_like(v, dtype=np.float64), v], [nu, d], device, wp.float64)
        return math.pi * d * d / 8.0 * rho_f * cd_v * v - w

    return _bracket_root(excess, np.geomspace(1e-9, 100.0, 4001))
