"""Liquid-bridge force of the wet-soil cohesion (paper eq. 29, the toroidal bridge of Sun & Sakai): the
device force the DEM step uses (its per-scene table, ``bridge_force``) and the per-call solve it is built
from (``bridge_force_solved``) against an independent float64 solution of the toroidal equations of Lian,
Thornton & Adams (1993), and at vanishing volume against the small-bridge limit 2 pi R* gamma cos(theta).

The reference solves the toroidal equations for unequal spheres in their published two-angle form (axial and
radial closure of the meridian circle, volume by Gauss-Legendre quadrature of pi y^2 dx over the arc,
spherical caps subtracted) by nested bisection in float64 numpy, with no code shared with the device path
(which uses the anti-homologous closed form for b2, Gauss quadrature and a fixed secant count in float32).
"""

import math

import numpy as np

from warp_sphdem.validate import Check

NAME = "bridge-force"
TITLE = "liquid-bridge force vs the toroidal model (float64) and its small-bridge limit"
RESOLUTIONS = ("ci", "coarse")  # samples: 2,000 / 20,000
DEFAULT_CPU = "ci"
DEFAULT_GPU = "coarse"
SAMPLES = {"ci": 2000, "coarse": 20000}
GAMMA = 0.0728
# the table's and the solve's design target: 0.1 % of the force, well below the cohesion's own uncertainty
# (kappa, the bridge volumes)
REL_TOLERANCE = 1e-3
# at V / R^3 = 1e-10 the toroidal force is within 2 % of its V -> 0 limit, which it approaches slowly
LIMIT_TOLERANCE = 0.02
MODEL = "Lian, Thornton & Adams (1993), J. Colloid Interface Sci. 161:138-147, toroidal bridge, float64"

BETA_MAX = np.pi / 3.0  # same cap as kernels.solvers.cohesion.BETA_MAX


def _bisect(f, lo, hi, n=100):
    """Vectorised bisection for a sign change of f on [lo, hi] (f(lo), f(hi) of opposite sign)."""
    flo = f(lo)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        left = np.sign(fm) == np.sign(flo)
        lo = np.where(left, mid, lo)
        flo = np.where(left, fm, flo)
        hi = np.where(left, hi, mid)
    return 0.5 * (lo + hi)


def reference_geometry(b1, r1, r2, s, th):
    """b2, meridian radius r, circle centre (xc, yc) for half-filling angle b1 (float64)."""
    c1, s1 = np.cos(b1 + th), np.sin(b1 + th)

    def closure(b2):
        # radial closure times (cos(b1+th) + cos(b2+th)) / (2 cos((b1+b2)/2 + th)): the pole of r and the
        # spurious straight-line root b1 + b2 = pi - 2 th both cancel
        xn = s + r1 * (1 - np.cos(b1)) + r2 * (1 - np.cos(b2))
        return (r1 * np.sin(b1) - r2 * np.sin(b2)) * np.cos(0.5 * (b2 - b1)) - xn * np.sin(0.5 * (b2 - b1))

    b2 = _bisect(closure, np.full_like(b1, 1e-12), np.full_like(b1, np.pi / 2))
    c2 = np.cos(b2 + th)
    r = (s + r1 * (1 - np.cos(b1)) + r2 * (1 - np.cos(b2))) / (c1 + c2)
    xc = r1 * np.cos(b1) + r * c1
    yc = r1 * np.sin(b1) + r * s1
    return b2, r, xc, yc


_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)


def reference_volume(b1, r1, r2, s, th):
    """Bridge volume: pi int y^2 dx along the meridian arc, y = yc - r cos p, dx = r cos p dp for p from
    p1 = b1 + th - pi/2 to p2 = pi/2 - b2 - th, minus the two spherical caps. The integral is taken by
    64-point Gauss-Legendre quadrature (exact to round-off for this smooth integrand): its closed-form
    antiderivative is a difference of terms of order r^3, which loses every digit where the meniscus is
    nearly flat (b1 + b2 + 2 th -> pi, r -> infinity)."""
    b2, r, xc, yc = reference_geometry(b1, r1, r2, s, th)
    p1, p2 = b1 + th - np.pi / 2, np.pi / 2 - b2 - th
    half, mid = 0.5 * (p2 - p1), 0.5 * (p2 + p1)
    p = mid[..., None] + half[..., None] * _GL_X
    rr, yy = np.asarray(r)[..., None], np.asarray(yc)[..., None]
    integral = half * np.sum(_GL_W * (yy - rr * np.cos(p)) ** 2 * rr * np.cos(p), axis=-1)
    cap = lambda R, b: np.pi * R ** 3 * (1 - np.cos(b)) ** 2 * (2 + np.cos(b)) / 3
    return np.pi * integral - cap(r1, b1) - cap(r2, b2)


def reference_force(r1, r2, s, volume, th, gamma):
    """Force in N: solve V(b1) = volume by bisection (b1 capped at BETA_MAX), then
    F = dp pi rho^2 + 2 pi gamma rho cos(phi) at the neck or the nearest contact line."""
    r1, r2, s, volume, th = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (r1, r2, s, volume, th)))
    swap = r1 > r2
    ra, rb = np.where(swap, r2, r1), np.where(swap, r1, r2)
    # in units of the smaller radius: the closed-form volume cancels badly for tiny b1 in SI magnitudes
    scale = ra
    ra, rb, s, volume = ra / scale, rb / scale, np.maximum(s, 0.0) / scale, volume / scale ** 3
    lo, hi = np.full_like(ra, 1e-7), np.full_like(ra, BETA_MAX)
    vmax = reference_volume(hi, ra, rb, s, th)
    b1 = _bisect(lambda b: reference_volume(b, ra, rb, s, th) - volume, lo, hi, n=80)
    b1 = np.where(volume >= vmax, BETA_MAX, b1)
    b2, r, xc, yc = reference_geometry(b1, ra, rb, s, th)
    x1, y1 = ra * np.cos(b1), ra * np.sin(b1)
    x2, y2 = ra + rb + s - rb * np.cos(b2), rb * np.sin(b2)
    p1, p2 = b1 + th - np.pi / 2, np.pi / 2 - b2 - th
    inside = (np.minimum(x1, x2) <= xc) & (xc <= np.maximum(x1, x2)) & (np.sign(p1) != np.sign(p2))
    # neck inside: y = rho_in = yc - r, phi = 0; else the contact line nearest the circle's extremum
    near1 = np.abs(p1) <= np.abs(p2)
    y = np.where(inside, yc - r, np.where(near1, y1, y2))
    cphi = np.where(inside, 1.0, np.where(near1, np.cos(p1), np.cos(p2)))
    dp = gamma * (1.0 / r - cphi / y)
    f = dp * np.pi * y * y + 2 * np.pi * gamma * y * cphi
    ruptured = (volume <= 0) | (s > (1 + th / 2) * np.cbrt(np.maximum(volume, 0)))
    # the model only attracts: a convex bridge (theta near pi/2) whose pressure would push is dropped
    return np.where(ruptured | (y <= 0), 0.0, np.maximum(f, 0.0) * scale)


def sample(n, seed=0):
    """Random bridges over the model's range: R2/R1 in [1, 3] (diameter_spread <= 0.5), theta in
    [0, pi/2], V/R1^3 log-uniform in [1e-6, 0.3], gap/s_c in [0, 1) (a fifth exactly at contact)."""
    rng = np.random.default_rng(seed)
    r1 = np.full(n, 1.5e-3)
    r2 = r1 * (1 + 2 * rng.random(n))
    th = rng.random(n) * np.pi / 2
    th[: n // 10] = 0.0
    th[n // 10: n // 5] = np.pi / 2
    v = np.exp(rng.uniform(np.log(1e-6), np.log(0.3), n)) * r1 ** 3
    sc = (1 + th / 2) * np.cbrt(v)
    gap = sc * rng.random(n) * 0.999
    gap[rng.random(n) < 0.2] = 0.0
    return r1, r2, gap, v, th


def sample_table(n, seed=1, thetas=(0.0, 0.1, 0.2)):
    """Bridges over the tabulated range and past it: R2/R1 in [1, 3], theta from ``thetas`` (a table each),
    V/R1^3 log-uniform in [1e-6, 20] (below 3e-4 the table falls back to the solve; above ~0.9 for equal
    spheres the pendular cap holds), gap/s_c in [0, 1) (a fifth at contact, a fifth of equal spheres)."""
    rng = np.random.default_rng(seed)
    r1 = np.full(n, 1.5e-3)
    r2 = r1 * (1 + 2 * rng.random(n))
    r2[rng.random(n) < 0.2] = r1[0]
    th = np.asarray(thetas)[rng.integers(0, len(thetas), n)]
    v = np.exp(rng.uniform(np.log(1e-6), np.log(20.0), n)) * r1 ** 3
    sc = (1 + th / 2) * np.cbrt(v)
    gap = sc * rng.random(n) * 0.999
    gap[rng.random(n) < 0.2] = 0.0
    return r1, r2, gap, v, th



def _max_rel(f_dev, f_ref, r1, r2):
    f0 = 2 * np.pi * GAMMA * (2 * r1 * r2 / (r1 + r2))  # 2 pi gamma R*: the force scale
    ok = f_ref > 1e-6 * f0
    return float(np.max(np.abs(f_dev[ok] / f_ref[ok] - 1))), int(ok.sum())


def run(resolution, device):
    from warp_sphdem.solvers import cohesion

    n = SAMPLES[resolution]
    checks = []
    r1, r2, gap, v, th = tr1, tr2, tgap, tv, tth = sample_table(n)
    inside = v / r1 ** 3 >= 3e-4  # below, the table falls back to the solve (checked next)
    f_tab = cohesion.bridge_force(r1, r2, gap, v, th, GAMMA, device=device)
    err, k = _max_rel(f_tab[inside], reference_force(r1, r2, gap, v, th, GAMMA)[inside], r1[inside], r2[inside])
    checks.append(Check("tabulated force (the DEM step's): max relative error", err, MODEL, REL_TOLERANCE, "max",
                        kind="analytic", note=f"{k} bridges, R2/R1 1-3, theta 0/0.1/0.2 rad, V/R1^3 3e-4-20"))
    past = cohesion.bridge_force(tr1, tr2, tgap + 1.001 * (1 + tth / 2) * np.cbrt(tv), tv, tth, GAMMA, device=device)
    checks.append(Check("no force past the rupture distance (1 + theta/2) V^(1/3)", int(np.count_nonzero(past)) == 0,
                        "Lian et al. (1993) rupture distance", None, "true", kind="analytic",
                        note=f"{int(np.count_nonzero(past))} of {len(past)} nonzero"))
    r1, r2, gap, v, th = sample(n)
    f_sol = cohesion.bridge_force_solved(r1, r2, gap, v, th, GAMMA, device=device)
    err, k = _max_rel(f_sol, reference_force(r1, r2, gap, v, th, GAMMA), r1, r2)
    checks.append(Check("per-call solve: max relative error", err, MODEL, REL_TOLERANCE, "max", kind="analytic",
                        note=f"{k} bridges, R2/R1 1-3, theta 0-pi/2, V/R1^3 1e-6-0.3"))
    worst = 0.0
    for ratio in (1.0, 2.5):
        for theta in (0.0, 0.6, 1.2):
            rb = ratio * 1.5e-3
            rstar = 2 * 1.5e-3 * rb / (1.5e-3 + rb)
            f = cohesion.bridge_force_solved(1.5e-3, rb, 0.0, 1e-10 * 1.5e-3 ** 3, theta, GAMMA, device=device)
            worst = max(worst, abs(float(f) / (2 * math.pi * rstar * GAMMA * math.cos(theta)) - 1.0))
    checks.append(Check("small-bridge limit at contact: max relative deviation", worst,
                        "2 pi R* gamma cos(theta) (Willett et al. 2000, Langmuir 16:9396-9405)", LIMIT_TOLERANCE,
                        "max", kind="analytic", note="V/R^3 = 1e-10, R2/R1 = 1, 2.5, theta = 0, 0.6, 1.2 rad"))
    return checks
