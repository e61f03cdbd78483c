"""Tabulated liquid-bridge force (device code): the toroid of :mod:`~warp_sphdem.kernels.solvers.cohesion`
solved once per scene on a fixed grid, interpolated by the DEM step.

A bridge's force in units of gamma R1 depends on (s/R1, V/R1^3, R2/R1, theta) only ((T1)-(T6) are
scale-free), and theta is one number per scene. The grid is the same for every scene, so that the host
``bridge_force`` and the solver agree bitwise for one theta:

- xi in [0, 1] (:func:`table_coordinate`) from contact to the rupture distance s_c = (1 + theta/2) v^(1/3):
  the gap range ends exactly at rupture, and the steep drop of small bridges near contact (width
  ~ sqrt(V/R), Rabinovich et al. 2005, Langmuir 21, 10992) is resolved;
- y = ln v in [TABLE_LNV0, TABLE_LNV0 + (TABLE_NY - 1) TABLE_DLNV];
- r = R2/R1 in planes 1 + k TABLE_DR (as many as the scene's size spread needs).

Trilinear interpolation. The node values are the unclamped toroid (b1 up to BETA_EXT, a smooth
continuation past the pendular cap), so that cells crossing the cap at BETA_MAX interpolate a smooth
function; the capped branch (V >= V(BETA_MAX, s): the force of b1 = BETA_MAX, as the per-call solve
returns) comes from its own smooth tables over (s/R1, r): ln V(BETA_MAX, s) and F(BETA_MAX, s). Outside
the table (v or r beyond it, theta > TABLE_THETA_MAX) the per-call solve runs. Why a table: the per-call
solve (a dozen toroid evaluations, each with its trigonometry) would otherwise run for every separated
bridged pair every step. Accuracy: validation/bridge-force/.
"""

import warp as wp

from warp_sphdem.kernels.solvers.cohesion import (BETA_MAX, filling_angle_solve, liquid_bridge_force,
                                                  toroidal_bridge, within_rupture)

TABLE_NX = wp.constant(65)
TABLE_NY = wp.constant(150)
TABLE_LNV0 = wp.constant(-8.111728083308073)  # ln 3e-4
TABLE_DLNV = wp.constant(0.075)  # ln v step: up to v = 2.1e1
TABLE_DR = wp.constant(0.1)
TABLE_THETA_MAX = 0.2  # rad: larger contact angles take the per-call solve (kinks of the neck clamp)
TABLE_NS = wp.constant(129)  # nodes of the capped-branch tables in s / R1 over [0, s_c(v_max)]
TABLE_SECANT_STEPS = 10
BETA_EXT = wp.constant(1.4)  # rad, cap of the continuation at the table nodes


@wp.struct
class BridgeTable:
    """Per-scene table of the toroidal bridge force (see the module docstring)."""
    force: wp.array(dtype=float)  # F / (gamma R1) at (k * TABLE_NY + iy) * TABLE_NX + ix
    sat_lnv: wp.array(dtype=float)  # ln [V(BETA_MAX, s) / R1^3] at k * TABLE_NS + js
    sat_force: wp.array(dtype=float)  # F(BETA_MAX, s) / (gamma R1) at k * TABLE_NS + js
    theta: float  # rad, contact angle the table was built for (clamped to [0, pi/2])
    planes: int  # radius-ratio planes, >= 2 (0: no table, every call solves)
    ds: float  # s / R1 step of the capped-branch tables


@wp.func
def table_s_max(theta: float):
    """Largest s / R1 of the tables: the rupture distance of the largest tabulated volume."""
    return (1.0 + 0.5 * theta) * wp.exp((TABLE_LNV0 + float(TABLE_NY - 1) * TABLE_DLNV) / 3.0)


@wp.func
def table_coordinate(s: float, v: float, theta: float):
    """Gap coordinate xi in [0, 1] of the table (s = 0 .. s_c in units R1): the mean of s / s_c and
    q(s) / q(s_c), q = z / (1 + z), z = s / sqrt(v). The second resolves the drop near contact, whose width
    scales as sqrt(V / R) (Rabinovich et al. 2005), the first the steep end of thin bridges near rupture."""
    rv = wp.sqrt(v)
    sc = (1.0 + 0.5 * theta) * wp.cbrt(v)
    zc = sc / rv
    z = s / rv
    return wp.clamp(0.5 * (s / sc + z * (1.0 + zc) / ((1.0 + z) * zc)), 0.0, 1.0)


@wp.func
def table_gap(xi: float, v: float, theta: float):
    """Inverse of :func:`table_coordinate` by bisection (table build only): s / R1 at coordinate ``xi``."""
    sc = (1.0 + 0.5 * theta) * wp.cbrt(v)
    lo = float(0.0)
    hi = sc
    for _i in range(40):
        mid = 0.5 * (lo + hi)
        if table_coordinate(mid, v, theta) < xi:
            lo = mid
        else:
            hi = mid
    if xi >= 1.0:
        return sc
    if xi <= 0.0:
        return 0.0
    return 0.5 * (lo + hi)


@wp.kernel
def build_bridge_table(bt: BridgeTable):
    """One thread per force node (k, iy, ix): the unclamped toroid at the node (float32, more secant
    steps than the per-call solve)."""
    n = wp.tid()
    ix = n % TABLE_NX
    iy = (n // TABLE_NX) % TABLE_NY
    k = n // (TABLE_NX * TABLE_NY)
    rr = 1.0 + float(k) * TABLE_DR
    v = wp.exp(TABLE_LNV0 + float(iy) * TABLE_DLNV)
    s = table_gap(float(ix) / float(TABLE_NX - 1), v, bt.theta)
    res = filling_angle_solve(v, rr, s, bt.theta, BETA_EXT, TABLE_SECANT_STEPS)
    bt.force[n] = res[1]


@wp.kernel
def build_bridge_table_cap(bt: BridgeTable):
    """One thread per capped-branch node (k, js): the toroid of b1 = BETA_MAX at s = js ds."""
    n = wp.tid()
    js = n % TABLE_NS
    k = n // TABLE_NS
    rr = 1.0 + float(k) * TABLE_DR
    res = toroidal_bridge(BETA_MAX, rr, float(js) * bt.ds, bt.theta)
    bt.sat_lnv[n] = wp.log(wp.max(res[0], 1.0e-30))
    bt.sat_force[n] = res[1]


@wp.func
def _cap_lerp(a: wp.array(dtype=float), k: int, wr: float, fs: float):
    # bilinear in (plane k + wr, s node fs) of a capped-branch table
    js = wp.min(int(fs), TABLE_NS - 2)
    ws = fs - float(js)
    b0 = k * TABLE_NS + js
    b1 = b0 + TABLE_NS
    lo = a[b0] + ws * (a[b0 + 1] - a[b0])
    if wr > 0.0:
        hi = a[b1] + ws * (a[b1 + 1] - a[b1])
        lo = lo + wr * (hi - lo)
    return lo


@wp.func
def _table_force(bt: BridgeTable, ra: float, rr: float, gap: float, v: float, lnv: float):
    """F / (gamma R1) by trilinear interpolation at (gap, v = V / R1^3, rr = R2 / R1), inputs held to the
    table's range."""
    fy = wp.clamp((lnv - TABLE_LNV0) / TABLE_DLNV, 0.0, float(TABLE_NY - 1))
    fr = wp.clamp((rr - 1.0) / TABLE_DR, 0.0, float(bt.planes - 1))
    k = wp.min(int(fr), bt.planes - 2)
    wr = fr - float(k)
    s = wp.max(gap, 0.0) / ra
    fs = wp.min(s / bt.ds, float(TABLE_NS - 1))
    f = float(0.0)
    if lnv >= _cap_lerp(bt.sat_lnv, k, wr, fs):
        # past the pendular cap: the force of b1 = BETA_MAX at this gap
        f = _cap_lerp(bt.sat_force, k, wr, fs)
    else:
        fx = table_coordinate(s, v, bt.theta) * float(TABLE_NX - 1)
        ix = wp.min(int(fx), TABLE_NX - 2)
        iy = wp.min(int(fy), TABLE_NY - 2)
        wx = fx - float(ix)
        wy = fy - float(iy)
        b = (k * TABLE_NY + iy) * TABLE_NX + ix
        c00 = bt.force[b] + wx * (bt.force[b + 1] - bt.force[b])
        c01 = bt.force[b + TABLE_NX] + wx * (bt.force[b + TABLE_NX + 1] - bt.force[b + TABLE_NX])
        f = c00 + wy * (c01 - c00)
        if wr > 0.0:  # equal spheres (r = 1 exactly) read one plane
            b2 = b + TABLE_NX * TABLE_NY
            c10 = bt.force[b2] + wx * (bt.force[b2 + 1] - bt.force[b2])
            c11 = bt.force[b2 + TABLE_NX] + wx * (bt.force[b2 + TABLE_NX + 1] - bt.force[b2 + TABLE_NX])
            f = f + wr * (c10 + wy * (c11 - c10) - f)
    return wp.max(f, 0.0)


@wp.func
def in_table(bt: BridgeTable, rr: float, lnv: float):
    """Whether a bridge of ln(V / R1^3) = ``lnv`` between radii of ratio ``rr`` lies inside the table."""
    fy = (lnv - TABLE_LNV0) / TABLE_DLNV
    fr = (rr - 1.0) / TABLE_DR
    return bt.planes >= 2 and fy >= 0.0 and fy <= float(TABLE_NY - 1) and fr <= float(bt.planes - 1)


@wp.func
def bridge_force_tabulated(bt: BridgeTable, r1: float, r2: float, gap: float, volume: float,
                           surface_tension: float):
    """The force of :func:`liquid_bridge_force` (N, kappa not applied) at the table's contact angle
    ``bt.theta``, by trilinear interpolation of the per-scene table; the same rupture rule (0 past s_c,
    exact), the same clamp to attraction. Falls back to the per-call solve where the pair lies outside the
    table."""
    if volume <= 0.0 or r1 <= 0.0 or r2 <= 0.0 or surface_tension <= 0.0:
        return 0.0
    if not within_rupture(gap, volume, bt.theta):
        return 0.0
    ra = wp.min(r1, r2)
    rr = wp.max(r1, r2) / ra
    v = volume / (ra * ra * ra)
    lnv = wp.log(v)
    if not in_table(bt, rr, lnv):
        return liquid_bridge_force(r1, r2, gap, volume, bt.theta, surface_tension)
    return _table_force(bt, ra, rr, gap, v, lnv) * surface_tension * ra


@wp.func
def bridge_force_table_only(bt: BridgeTable, r1: float, r2: float, gap: float, volume: float,
                            surface_tension: float):
    """:func:`bridge_force_tabulated` without the per-call solve: for scenes whose every bridge lies inside
    the table (the host checks the scene's range of V / R1^3 and R2 / R1:
    :func:`warp_sphdem.solvers.cohesion.table_covers`), so that the DEM contact kernel does not carry the
    solve's code and registers. Inputs outside are held to the table's edge."""
    if volume <= 0.0 or r1 <= 0.0 or r2 <= 0.0 or surface_tension <= 0.0:
        return 0.0
    if not within_rupture(gap, volume, bt.theta):
        return 0.0
    ra = wp.min(r1, r2)
    rr = wp.max(r1, r2) / ra
    v = volume / (ra * ra * ra)
    return _table_force(bt, ra, rr, gap, v, wp.log(v)) * surface_tension * ra
