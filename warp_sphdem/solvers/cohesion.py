"""Host access to the liquid-bridge model of ``kernels/solvers/cohesion.py`` and its per-scene table
(``kernels/solvers/cohesion_table.py``; paper section 3.6, eq. 29).

:func:`bridge_force` and :func:`rupture_distance` launch a kernel that calls the same ``@wp.func`` the DEM
contact kernel uses (``bridge_force_tabulated`` on the same per-contact-angle table that
:func:`bridge_table` builds for a scene), so users can inspect and calibrate the model with the solver's own
float32 numbers. :func:`bridge_force_solved` evaluates the per-call toroid solve the table is built from.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import cohesion as _k
from warp_sphdem.kernels.solvers import cohesion_table as _t

__all__ = ["bridge_force", "bridge_force_solved", "bridge_table", "rupture_distance", "bridge_volume"]

RADIUS_RATIO_MAX = 3.0  # soil.diameter_spread <= 0.5: (1 + 0.5) / (1 - 0.5)
_TABLES: dict = {}
_TABLE_CACHE = 16


def _planes(radius_ratio_max: float) -> int:
    # one plane past the largest ratio, so that interior cells never depend on the plane count
    return max(2, int(math.ceil((max(radius_ratio_max, 1.0) - 1.0) / float(_t.TABLE_DR) - 1e-6)) + 2)


def bridge_table(contact_angle: float, radius_ratio_max: float = 1.0, *, device=None):
    """The per-scene force table of ``kernels.solvers.cohesion_table.bridge_force_tabulated`` for one
    contact angle (rad) and radius ratios up to ``radius_ratio_max`` (R_large / R_small), built on
    ``device`` by the toroid solve at every node (cached: a table for a given angle and ratio range is
    built once). Angles above ``kernels.solvers.cohesion_table.TABLE_THETA_MAX`` get an empty table (every
    call solves)."""
    device = wp.get_device(device)
    theta = float(np.float32(min(max(float(contact_angle), 0.0), 0.5 * math.pi)))
    planes = _planes(radius_ratio_max)
    key = (theta, str(device))
    bt = _TABLES.get(key)
    if bt is not None and (bt.planes >= planes or bt.planes == 0):
        return bt
    if theta > _t.TABLE_THETA_MAX:
        bt = empty_bridge_table(device)  # past the table's validated range: every call solves
        bt.theta = theta
        _TABLES[key] = bt
        return bt
    bt = _t.BridgeTable()
    bt.theta = theta
    bt.planes = planes
    s_max = (1.0 + 0.5 * theta) * math.exp((float(_t.TABLE_LNV0) + (int(_t.TABLE_NY) - 1) * float(_t.TABLE_DLNV)) / 3.0)
    bt.ds = float(np.float32(s_max / (int(_t.TABLE_NS) - 1)))
    nf = planes * int(_t.TABLE_NY) * int(_t.TABLE_NX)
    ns = planes * int(_t.TABLE_NS)
    bt.force = wp.zeros(nf, dtype=float, device=device)
    bt.sat_lnv = wp.zeros(ns, dtype=float, device=device)
    bt.sat_force = wp.zeros(ns, dtype=float, device=device)
    wp.launch(_t.build_bridge_table, dim=nf, inputs=[bt], device=device)
    wp.launch(_t.build_bridge_table_cap, dim=ns, inputs=[bt], device=device)
    if len(_TABLES) >= _TABLE_CACHE:
        _TABLES.pop(next(iter(_TABLES)))
    _TABLES[key] = bt
    return bt


def table_covers(bt, water_content: float, density_ratio: float, radius_ratio_max: float, max_bridges: int) -> bool:
    """Whether every bridge a scene can form lies inside table ``bt``, so that the DEM step may use the
    table alone (``kernels.solvers.cohesion_table.bridge_force_table_only``): its contact angle tabulated,
    radius ratios up to ``radius_ratio_max`` in its planes, and V / R1^3 of the sharing rule of
    ``kernels.solvers.cohesion.bridge_volume_from_water`` inside its range for 1 to ``max_bridges`` bridges a
    particle (the neighbour-list capacity) and radius ratios 1 to ``radius_ratio_max``:
    v = w (rho_s / rho_w) (2 pi / 3) (1 / n_a + rr^3 / n_b)."""
    if bt.planes < 2 or radius_ratio_max > 1.0 + float(_t.TABLE_DR) * (bt.planes - 1):
        return False
    c = max(float(water_content), 0.0) * float(density_ratio) * (2.0 / 3.0) * math.pi
    v_min = c * 2.0 / max(int(max_bridges), 1)
    v_max = c * (1.0 + float(radius_ratio_max) ** 3)
    lo = math.exp(float(_t.TABLE_LNV0))
    hi = math.exp(float(_t.TABLE_LNV0) + (int(_t.TABLE_NY) - 1) * float(_t.TABLE_DLNV))
    # a margin of 1e-3 in ln v for the float32 volume the kernel forms
    return v_min >= lo * 1.001 and v_max <= hi / 1.001


def empty_bridge_table(device=None):
    """A table with no nodes (``planes`` 0): every call solves; for dry scenes (never read)."""
    bt = _t.BridgeTable()
    bt.theta = 0.0
    bt.planes = 0
    bt.ds = 1.0
    for name in ("force", "sat_lnv", "sat_force"):
        setattr(bt, name, wp.zeros(1, dtype=float, device=device))
    return bt


@wp.kernel
def _bridge_force_kernel(bt: _t.BridgeTable, idx: wp.array(dtype=wp.int32), r1: wp.array(dtype=float),
                         r2: wp.array(dtype=float), gap: wp.array(dtype=float), volume: wp.array(dtype=float),
                         gamma: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = idx[wp.tid()]
    out[i] = _t.bridge_force_tabulated(bt, r1[i], r2[i], gap[i], volume[i], gamma[i])


@wp.kernel
def _bridge_force_solved_kernel(r1: wp.array(dtype=float), r2: wp.array(dtype=float), gap: wp.array(dtype=float),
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
    distance (1 + theta/2) V^(1/3). Evaluated in float32 by the device function the DEM solver calls
    (``bridge_force_tabulated``, on the table of :func:`bridge_table` for each distinct contact angle, radius
    ratios up to 3; angles outside [0, pi/2] take the per-call solve; interior table cells do not depend on
    the ratio range, so the numbers equal the solver's), on ``device`` (default: Warp's
    current default device). A new contact angle costs one table build."""
    arrays = np.broadcast_arrays(*[np.asarray(a) for a in (radius_a, radius_b, gap, volume, contact_angle,
                                                               surface_tension)])
    shape = arrays[0].shape
    n = int(np.prod(shape, dtype=np.int64))
    if n == 0:
        return np.zeros(shape)
    dev = wp.get_device(device)
    flat = [np.ascontiguousarray(a, dtype=np.float32).ravel() for a in arrays]
    th = flat[4]
    inside = (th >= 0.0) & (th <= np.float32(0.5 * math.pi))
    out = wp.zeros(n, dtype=float, device=dev)
    args = [wp.array(flat[j], dtype=float, device=dev) for j in (0, 1, 2, 3, 5)]
    ra, rb = np.minimum(flat[0], flat[1]), np.maximum(flat[0], flat[1])
    ratio = np.where(ra > 0, rb / np.where(ra > 0, ra, 1), 1.0)
    for t in np.unique(th[inside]):
        idx = np.nonzero(inside & (th == t))[0].astype(np.int32)
        # planes for the inputs' ratios (capped at 3); a larger ratio falls back to the per-call solve
        bt = bridge_table(float(t), float(min(ratio[idx].max(), RADIUS_RATIO_MAX)), device=dev)
        wp.launch(_bridge_force_kernel, dim=len(idx), inputs=[bt, wp.array(idx, dtype=wp.int32, device=dev)] + args + [out],
                  device=dev)
    f = out.numpy().astype(np.float64)
    if not inside.all():
        f = np.where(inside, f, bridge_force_solved(*flat, device=dev))
    f = f.reshape(shape)
    return (f if shape else float(f)) * kappa


def bridge_force_solved(radius_a, radius_b, gap, volume, contact_angle, surface_tension, *, device=None):
    """:func:`bridge_force` without kappa by the per-call toroid solve
    (``kernels.solvers.cohesion.liquid_bridge_force``), the function the tables are built from and fall
    back to."""
    return _launch(_bridge_force_solved_kernel, (radius_a, radius_b, gap, volume, contact_angle, surface_tension),
                   [_F] * 6, device)


def rupture_distance(volume, contact_angle, *, device=None):
    """Rupture separation s_c = (1 + theta/2) V^(1/3) in m (Lian, Thornton & Adams 1993)."""
    return _launch(_rupture_kernel, (volume, contact_angle), [_F] * 2, device)


def bridge_volume(water_content, radius_a, radius_b, density_solid, density_water, n_bridges_a=1,
                  n_bridges_b=1, *, device=None):
    """Bridge liquid volume in m^3 from the gravimetric water content (Shi & McCarthy 2008 sharing rule,
    see ``kernels.solvers.cohesion.bridge_volume_from_water``)."""
    return _launch(_volume_kernel, (water_content, radius_a, radius_b, density_solid, density_water,
                                    n_bridges_a, n_bridges_b), [_F] * 5 + [_I] * 2, device)
