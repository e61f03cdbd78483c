"""Host access to the interaction closures of :mod:`warp_sphdem.kernels.solvers.closures`.

Each function evaluates the same device function the solver uses (a kernel launch on the CPU device by
default), so that users can inspect the laws and tests can check them against independent formulas.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import closures as ck

__all__ = ["drag_coefficient", "inertial_coefficient", "particle_drag_force", "terminal_velocity",
           "schiller_naumann_terminal_velocity"]


def _launch(kernel, arrays, params, device):
    shape = np.broadcast(*arrays).shape
    flat = [np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np.float32).ravel() for a in arrays]
    n = max(flat[0].size, 1)
    dev_in = [wp.array(f if f.size else np.zeros(1, np.float32), dtype=float, device=device) for f in flat]
    out = wp.zeros(n, dtype=float, device=device)
    wp.launch(kernel, dim=n, inputs=[*dev_in, *params, out], device=device)
    return out.numpy()[: flat[0].size].reshape(shape).astype(np.float64)


def drag_coefficient(eps, speed, *, nu=1.0e-6, d=0.003, alpha_c=150.0, beta_c=1.75, eps_switch=0.8,
                     device="cpu"):
    """Momentum-exchange coefficient K (1/s): the fluid's resistance per unit mass is K (v_f - v_s)."""
    return _launch(ck.eval_drag_coefficient, [np.asarray(eps), np.asarray(speed)],
                   [float(nu), float(d), float(alpha_c), float(beta_c), float(eps_switch)], device)


def inertial_coefficient(eps, *, device="cpu"):
    return _launch(ck.eval_inertial_coefficient, [np.asarray(eps)], [], device)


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


def _wen_yu_force(eps, v, nu, rho_f, d):
    """Independent float64 form of the eps >= 0.8 law (no blend), for references."""
    re = max(eps * v * d / nu, 1e-300)
    cd = 24.0 / re * (1.0 + 0.15 * re ** 0.687) if re <= 1000.0 else 0.43
    vol = math.pi * d ** 3 / 6.0
    return 0.75 * cd * rho_f * v * v * eps ** -2.65 * eps * vol / d


def terminal_velocity(eps, *, d=0.003, rho_s=2600.0, rho_f=1000.0, nu=1.0e-6, g=9.81, **law):
    """Settling speed (m/s) at which the buoyant weight equals the solver's own drag law (the device
    function, blend included) at porosity eps: the reference of the settling-sphere scene."""
    vol = math.pi * d ** 3 / 6.0
    w = (rho_s - rho_f) * vol * g
    speeds = np.geomspace(1e-6, 50.0, 4001)
    f = particle_drag_force(np.full_like(speeds, eps), speeds, nu=nu, rho_f=rho_f, d=d, **law) - w
    k = int(np.argmax(f > 0))
    lo, hi = speeds[max(k - 1, 0)], speeds[k]
    return _bisect(lambda v: float(particle_drag_force(eps, v, nu=nu, rho_f=rho_f, d=d, **law)) - w, lo, hi, 40)


def schiller_naumann_terminal_velocity(*, d=0.003, rho_s=2600.0, rho_f=1000.0, nu=1.0e-6, g=9.81):
    """Terminal velocity of one sphere in an unbounded fluid with the Schiller-Naumann C_d (float64,
    independent of the device code): C_d = 24/Re (1 + 0.15 Re^0.687), 0.43 above Re = 1000."""
    vol = math.pi * d ** 3 / 6.0
    w = (rho_s - rho_f) * vol * g
    return _bisect(lambda v: _wen_yu_force(1.0, v, nu, rho_f, d) - w, 1e-9, 100.0)
