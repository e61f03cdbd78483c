"""Host access to the liquid-bridge model of ``kernels/cohesion.py`` (paper section 3.6, eq. 29).

:func:`bridge_force` and :func:`rupture_distance` launch a kernel that calls the same ``@wp.func`` the DEM
contact kernel uses, so users can inspect and calibrate the model with the solver's own float32 numbers.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import cohesion as _k

__all__ = ["bridge_force", "rupture_distance", "bridge_volume"]


@wp.kernel
def _bridge_force_kernel(r1: wp.array(dtype=float), r2: wp.array(dtype=float), gap: wp.array(dtype=float),
                         volume: wp.array(dtype=float), theta: wp.array(dtype=float),
                         gamma: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = _k.liquid_bridge_force(r1[i], r2[i], gap[i], volume[i], theta[i], gamma[i])


@wp.kernel
def _rupture_kernel(volume: wp.array(dtype=float), theta: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = _k.rupture_distance(volume[i], theta[i])


@wp.kernel
def _volume_kernel(w: wp.array(dtype=float), ra: wp.array(dtype=float), rb: wp.array(dtype=float),
                   rho_s: wp.array(dtype=float), rho_w: wp.array(dtype=float), na: wp.array(dtype=int),
                   nb: wp.array(dtype=int), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = _k.bridge_volume_from_water(w[i], ra[i], rb[i], rho_s[i], rho_w[i], na[i], nb[i])


def _launch(kernel, args, dtypes, device):
    arrays = np.broadcast_arrays(*[np.asarray(a) for a in args])
    shape = arrays[0].shape
    n = int(np.prod(shape, dtype=np.int64))
    if n == 0:
        return np.zeros(shape)
    device = wp.get_device(device)
    inputs = [wp.array(np.ascontiguousarray(a, dtype=t).ravel(), dtype=wt, device=device)
              for a, (t, wt) in zip(arrays, dtypes)]
    out = wp.zeros(n, dtype=float, device=device)
    wp.launch(kernel, dim=n, inputs=inputs + [out], device=device)
    res = out.numpy().astype(np.float64).reshape(shape)
    return res if shape else float(res)


_F = (np.float32, float)
_I = (np.int32, int)


def bridge_force(radius_a, radius_b, gap, volume, contact_angle, surface_tension, kappa=1.0, *, device=None):
    """Liquid-bridge force magnitude in N (attractive, along the centre line) from the toroidal model,
    times ``kappa`` (paper eq. 29). Inputs SI (m, m, m, m^3, rad, N/m), numpy arrays broadcast together;
    ``gap`` is the surface separation (<= 0 when touching or overlapping). Returns 0 past the rupture
    distance (1 + theta/2) V^(1/3). Evaluated in float32 by the device function the DEM solver calls, on
    ``device`` (default: Warp's current default device)."""
    f = _launch(_bridge_force_kernel, (radius_a, radius_b, gap, volume, contact_angle, surface_tension),
                [_F] * 6, device)
    return f * kappa


def rupture_distance(volume, contact_angle, *, device=None):
    """Rupture separation s_c = (1 + theta/2) V^(1/3) in m (Lian, Thornton & Adams 1993)."""
    return _launch(_rupture_kernel, (volume, contact_angle), [_F] * 2, device)


def bridge_volume(water_content, radius_a, radius_b, density_solid, density_water, n_bridges_a=1,
                  n_bridges_b=1, *, device=None):
    """Bridge liquid volume in m^3 from the gravimetric water content (Shi & McCarthy 2008 sharing rule,
    see ``kernels.cohesion.bridge_volume_from_water``)."""
    return _launch(_volume_kernel, (water_content, radius_a, radius_b, density_solid, density_water,
                                    n_bridges_a, n_bridges_b), [_F] * 5 + [_I] * 2, device)
