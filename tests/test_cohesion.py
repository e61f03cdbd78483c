"""Liquid-bridge cohesion (paper section 3.6, eq. 29): the device toroidal model against an independent
float64 solve of the published equations (Lian, Thornton & Adams 1993; Sun & Sakai 2018)."""

import math

import numpy as np
import pytest

from warp_sphdem.solvers import cohesion

GAMMA = 0.0728
R = 1.5e-3  # m, the paper's 3 mm grains


def _bisect(f, lo, hi, n=90):
    flo = f(lo)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _toroid(b1, r1, r2, s, th):
    """Toroidal bridge for half-filling angle b1 on sphere 1 from the meridian-circle closures
    r [cos(b1+th) + cos(b2+th)] = s + r1 (1 - cos b1) + r2 (1 - cos b2),
    r1 sin b1 + r sin(b1+th) = r2 sin b2 + r sin(b2+th);
    volume = pi int y^2 dx along the arc (Simpson, 4001 points) minus the spherical caps."""
    if r1 == r2:
        b2 = b1  # symmetric bridge: Lian et al.'s r = (s/2 + R (1 - cos b)) / cos(b + th)
    else:
        def radial(b2):  # radial closure with r eliminated by the axial one (times the common cosine)
            xn = s + r1 * (1 - math.cos(b1)) + r2 * (1 - math.cos(b2))
            return (r1 * math.sin(b1) - r2 * math.sin(b2)) * math.cos(0.5 * (b2 - b1)) - xn * math.sin(0.5 * (b2 - b1))
        b2 = _bisect(radial, 1e-12, math.pi / 2)
    r = (s + r1 * (1 - math.cos(b1)) + r2 * (1 - math.cos(b2))) / (math.cos(b1 + th) + math.cos(b2 + th))
    xc = r1 * math.cos(b1) + r * math.cos(b1 + th)
    yc = r1 * math.sin(b1) + r * math.sin(b1 + th)
    phi = np.linspace(b1 + th - math.pi / 2, math.pi / 2 - b2 - th, 4001)
    y = yc - r * np.cos(phi)
    dx = r * np.cos(phi)
    g = y * y * dx
    h = phi[1] - phi[0]
    integral = h / 3 * (g[0] + g[-1] + 4 * g[1:-1:2].sum() + 2 * g[2:-1:2].sum())
    cap = lambda rr, b: math.pi * rr ** 3 * (1 - math.cos(b)) ** 2 * (2 + math.cos(b)) / 3
    vol = math.pi * integral - cap(r1, b1) - cap(r2, b2)
    return dict(b2=b2, r=r, xc=xc, yc=yc, vol=vol, x1=r1 * math.cos(b1), x2=r1 + r2 + s - r2 * math.cos(b2))


def ref_force(r1, r2, gap, vol, th, gamma=GAMMA):
    """F = dp pi rho_in^2 + 2 pi gamma rho_in, dp = gamma (1/r - 1/rho_in), rho_in = yc - r (paper eq. 29
    without kappa); 0 past s_c = (1 + th/2) V^(1/3)."""
    if vol <= 0 or gap > (1 + th / 2) * vol ** (1 / 3):
        return 0.0
    r1, r2 = min(r1, r2), max(r1, r2)
    s = max(gap, 0.0)
    b1 = _bisect(lambda b: _toroid(b, r1, r2, s, th)["vol"] - vol, 1e-7 * 1, math.pi / 3, n=60)
    t = _toroid(b1, r1, r2, s, th)
    assert t["x1"] <= t["xc"] <= t["x2"], "these cases have the neck inside the bridge"
    rho = t["yc"] - t["r"]
    dp = gamma * (1 / t["r"] - 1 / rho)
    return dp * math.pi * rho ** 2 + 2 * math.pi * gamma * rho


CASES = [  # (r1, r2, gap / s_c, V / r1^3, theta)
    (R, R, 0.0, 1e-3, 0.0),      # equal spheres at contact
    (R, R, 0.3, 1e-2, 0.0),      # with a gap
    (R, R, 0.97, 2e-3, 0.0),     # near rupture
    (R, 2 * R, 0.0, 5e-3, 0.0),  # unequal radii at contact
    (R, 2.5 * R, 0.4, 2e-2, 0.0),
    (R, R, 0.2, 1e-2, 0.6),      # theta > 0
    (1.7 * R, R, 0.5, 3e-2, 0.4),  # unequal, theta > 0, larger sphere first
    (R, 3 * R, 0.9, 1e-3, 0.9),
]


@pytest.mark.parametrize("r1,r2,gfrac,vhat,th", CASES)
def test_force_matches_independent_solve(r1, r2, gfrac, vhat, th):
    v = vhat * min(r1, r2) ** 3
    gap = gfrac * (1 + th / 2) * v ** (1 / 3)
    expect = ref_force(r1, r2, gap, v, th)
    got = cohesion.bridge_force(r1, r2, gap, v, th, GAMMA)
    assert expect > 0
    # the tabulated path of the DEM step within the 1e-3 target, the per-call solve within 2e-4
    assert got == pytest.approx(expect, rel=1e-3)
    assert cohesion.bridge_force_solved(r1, r2, gap, v, th, GAMMA) == pytest.approx(expect, rel=2e-4)
    # symmetric in the two spheres
    assert cohesion.bridge_force(r2, r1, gap, v, th, GAMMA) == pytest.approx(got, rel=1e-5)


@pytest.mark.parametrize("ratio", [1.0, 2.5])
@pytest.mark.parametrize("th", [0.0, 0.6, 1.2])
def test_small_bridge_limit(ratio, th):
    """F -> 2 pi R* gamma cos(theta) at contact as V -> 0, R* = 2 R1 R2 / (R1 + R2) (harmonic mean)."""
    r2 = ratio * R
    rstar = 2 * R * r2 / (R + r2)
    f0 = 2 * math.pi * rstar * GAMMA * math.cos(th)
    vols = np.array([1e-6, 1e-8, 1e-10]) * R ** 3
    err = np.abs(cohesion.bridge_force(R, r2, 0.0, vols, th, GAMMA) / f0 - 1)
    assert np.all(np.diff(err) < 0)  # converges as the bridge shrinks
    assert err[-1] < 0.02


def test_zero_past_rupture_and_without_liquid():
    v, th = 1e-2 * R ** 3, 0.5
    sc = cohesion.rupture_distance(v, th)
    assert sc == pytest.approx((1 + th / 2) * v ** (1 / 3), rel=1e-6)
    f = cohesion.bridge_force(R, R, np.array([0.99 * sc, 1.01 * sc, 10 * sc]), v, th, GAMMA)
    assert f[0] > 0 and f[1] == 0 and f[2] == 0
    for theta in (0.0, th):  # the tabulated path (theta <= 0.2) and the per-call solve: the same s_c, to 1e-4
        sc = cohesion.rupture_distance(v, theta)
        f = cohesion.bridge_force(R, R, np.array([0.9999 * sc, 1.0001 * sc]), v, theta, GAMMA)
        assert f[0] > 0 and f[1] == 0, theta
    assert cohesion.bridge_force(R, R, 0.0, 0.0, th, GAMMA) == 0.0


def test_overlap_counts_as_contact_and_force_decreases_with_gap():
    v = 1e-2 * R ** 3
    sc = cohesion.rupture_distance(v, 0.0)
    gaps = np.concatenate([[-0.1 * R], np.linspace(0, 0.999 * sc, 40)])
    f = cohesion.bridge_force(R, R, gaps, v, 0.0, GAMMA)
    assert f[0] == f[1]
    assert np.all(np.diff(f[1:]) < 0)


def test_kappa_and_broadcasting():
    v = np.array([1e-3, 1e-2])[:, None] * R ** 3
    th = np.array([0.0, 0.3, 0.6])
    f1 = cohesion.bridge_force(R, R, 0.0, v, th, GAMMA)
    f15 = cohesion.bridge_force(R, R, 0.0, v, th, GAMMA, kappa=15.0)
    assert f1.shape == (2, 3)
    np.testing.assert_allclose(f15, 15 * f1, rtol=1e-12)
    assert isinstance(cohesion.bridge_force(R, R, 0.0, 1e-12, 0.0, GAMMA), float)


def test_no_nan_over_the_schema_range():
    """Grid over gap (overlap to far past rupture), volume (0 to a water content of 1 on one bridge), angle
    [0, pi/2] (schema range) and radius ratio [1, 3]: finite and >= 0 everywhere."""
    ratios = np.array([1.0, 1.5, 3.0])
    th = np.array([0.0, 1e-4, 0.5, 1.0, 1.5, math.pi / 2])
    vmax = cohesion.bridge_volume(1.0, R, R, 2600.0, 1000.0, 1, 1)
    vols = np.concatenate([[0.0, 1e-30], np.geomspace(1e-16, vmax, 12)])
    gfrac = np.array([-1.0, 0.0, 1e-7, 1e-3, 0.1, 0.5, 0.9, 0.999, 1.0, 1.001, 3.0])
    rr, tt, vv, gg = np.meshgrid(ratios, th, vols, gfrac, indexing="ij")
    gap = np.where(gg < 0, -0.1 * R, gg * (1 + tt / 2) * np.cbrt(vv))
    f = cohesion.bridge_force(R, rr * R, gap, vv, tt, GAMMA)
    assert np.all(np.isfinite(f))
    assert np.all(f >= 0)
    assert np.all(f[gg > 1.0] == 0)
    assert np.all(f[..., 0, :] == 0)  # no liquid
    # never above the contact-limit scale by more than the large-bridge (Laplace) gain
    rstar = 2 * rr * R / (1 + rr)
    assert np.all(f <= 2 * 2 * math.pi * rstar * GAMMA + 1e-12)


def test_bridge_volume_rule():
    """Shi & McCarthy (2008): each particle gives half its water, shared equally among its bridges."""
    w, rho_s, rho_w = 0.05, 2600.0, 1000.0
    vw = lambda r: w * rho_s / rho_w * 4 / 3 * math.pi * r ** 3
    got = cohesion.bridge_volume(w, R, 2 * R, rho_s, rho_w, 4, 6)
    assert got == pytest.approx(vw(R) / 8 + vw(2 * R) / 12, rel=1e-6)
    assert cohesion.bridge_volume(w, R, R, rho_s, rho_w, 0, 0) == pytest.approx(vw(R), rel=1e-6)


def test_table_matches_per_call_solve_over_its_range():
    """The per-scene table (kernels.solvers.cohesion_table.bridge_force_tabulated) against the per-call
    toroid solve it is built from, over gap (contact .. rupture), volume (the table's 3e-4 .. 20 R^3, across
    the pendular cap) and radius ratio: within 1e-3 relative, 0 past rupture, finite."""
    th = 0.0
    v = np.geomspace(3.1e-4, 19.0, 23)[:, None, None] * R ** 3
    ratio = np.array([1.0, 1.37, 2.9])[None, :, None]
    gfrac = np.concatenate([np.linspace(0.0, 0.999, 19), [1.001, 2.0]])[None, None, :]
    gap = gfrac * (1 + th / 2) * np.cbrt(v)
    ft = cohesion.bridge_force(R, ratio * R, gap, v, th, GAMMA)
    fs = cohesion.bridge_force_solved(R, ratio * R, gap, v, th, GAMMA)
    assert np.all(np.isfinite(ft))
    inside = np.broadcast_to(gfrac <= 1.0, ft.shape)
    assert np.all(ft[~inside] == 0)
    assert np.max(np.abs(ft[inside] / fs[inside] - 1)) < 1e-3


def test_outside_the_table_the_solve_runs():
    """Volumes below the table, large contact angles and radius ratios past 3 take the per-call solve."""
    r2 = np.array([1.0, 3.5]) * R
    for v, th in ((1e-5 * R ** 3, 0.0), (1e-2 * R ** 3, 1.0), (1e-2 * R ** 3, 0.0)):
        gap = 0.3 * (1 + th / 2) * v ** (1 / 3)
        ft, fs = cohesion.bridge_force(R, r2, gap, v, th, GAMMA), cohesion.bridge_force_solved(R, r2, gap, v, th, GAMMA)
        if th > 0 or v < 3e-4 * R ** 3:
            assert np.all(ft == fs)
        else:
            assert ft[1] == fs[1] and ft[0] == pytest.approx(fs[0], rel=1e-3)
