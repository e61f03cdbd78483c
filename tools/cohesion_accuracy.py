"""Cost and error of the device liquid-bridge force (kernels/cohesion.py) against a tight float64 reference:
the tabulated path of the DEM step (``bridge_force_tabulated`` via ``bridge_force``) and the per-call solve
it is built from (``liquid_bridge_force`` via ``bridge_force_solved``).

The reference solves the toroidal equations of Lian, Thornton & Adams (1993) for unequal spheres in their
published two-angle form (axial and radial closure of the meridian circle, volume by the closed-form
integral of pi y^2 dx over the arc, spherical caps subtracted) by nested bisection in float64 numpy, with
no code shared with the device path (which uses the anti-homologous closed form for b2, Gauss quadrature
and a fixed secant count in float32).

    /tmp/venv/bin/python tools/cohesion_accuracy.py [--samples 20000] [--pairs 1000000] [--out docs/cohesion_accuracy.json]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import time

import numpy as np
import warp as wp

BETA_MAX = np.pi / 3.0  # same cap as kernels.cohesion.BETA_MAX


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


def reference_volume(b1, r1, r2, s, th):
    b2, r, xc, yc = reference_geometry(b1, r1, r2, s, th)
    p1, p2 = b1 + th - np.pi / 2, np.pi / 2 - b2 - th

    def prim(p):  # int (yc - r cos p)^2 r cos p dp
        sp = np.sin(p)
        return r * (yc ** 2 * sp - yc * r * (p + sp * np.cos(p)) + r * r * (sp - sp ** 3 / 3))

    cap = lambda R, b: np.pi * R ** 3 * (1 - np.cos(b)) ** 2 * (2 + np.cos(b)) / 3
    return np.pi * (prim(p2) - prim(p1)) - cap(r1, b1) - cap(r2, b2)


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


def _errors(f_dev, f_ref, r1, r2, gap, v, th):
    f0 = 2 * np.pi * 0.0728 * (2 * r1 * r2 / (r1 + r2))  # 2 pi gamma R*: the force scale
    ok = f_ref > 1e-6 * f0
    rel = np.abs(f_dev[ok] / f_ref[ok] - 1)
    worst = np.argsort(-np.where(ok, np.abs(f_dev / np.where(ok, f_ref, 1) - 1), 0))[:3]
    return {"samples_compared_relative": int(ok.sum()), "max_relative_error": float(rel.max()),
            "rms_relative_error": float(np.sqrt(np.mean(rel ** 2))), "p99_relative_error": float(np.percentile(rel, 99)),
            "max_error_over_2pi_gamma_rstar": float((np.abs(f_dev - f_ref) / f0).max()),
            "nan_or_inf": int((~np.isfinite(f_dev)).sum()),
            "worst_cases": [{"r2_over_r1": float(r2[j] / r1[j]), "theta": float(th[j]),
                             "v_over_r1_cubed": float(v[j] / r1[j] ** 3),
                             "gap_over_sc": float(gap[j] / ((1 + th[j] / 2) * np.cbrt(v[j]))),
                             "f_ref_N": float(f_ref[j]), "f_dev_N": float(f_dev[j])} for j in worst]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--pairs", type=int, default=1_000_000)
    ap.add_argument("--out", default="docs/cohesion_accuracy.json")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    from warp_sphdem.solvers import cohesion as hc
    from warp_sphdem.kernels.solvers import cohesion as kc

    gamma = 0.0728
    r1, r2, gap, v, th = sample(args.samples)
    t0 = time.perf_counter()
    f_ref = reference_force(r1, r2, gap, v, th, gamma)
    t_ref = time.perf_counter() - t0
    f_dev = hc.bridge_force_solved(r1, r2, gap, v, th, gamma, device="cpu")
    f0 = 2 * np.pi * gamma * (2 * r1 * r2 / (r1 + r2))  # 2 pi gamma R*: the force scale
    ok = f_ref > 1e-6 * f0
    rel = np.abs(f_dev[ok] / f_ref[ok] - 1)
    absn = np.abs(f_dev - f_ref) / f0
    worst = np.argsort(-np.where(ok, np.abs(f_dev / np.where(ok, f_ref, 1) - 1), 0))[:5]

    # cost: kernel over N pairs on the CPU, compiled, timed after a warm-up launch
    n = args.pairs
    rep = np.resize(np.arange(args.samples), n)
    arrs = [wp.array(a[rep].astype(np.float32), dtype=float, device="cpu") for a in (r1, r2, gap, v, th)]
    g = wp.full(n, gamma, dtype=float, device="cpu")
    out = wp.zeros(n, dtype=float, device="cpu")

    @wp.kernel
    def copy_kernel(a: wp.array(dtype=float), b: wp.array(dtype=float), c: wp.array(dtype=float),
                    d: wp.array(dtype=float), e: wp.array(dtype=float), f: wp.array(dtype=float),
                    o: wp.array(dtype=float)):
        i = wp.tid()
        o[i] = a[i] + b[i] + c[i] + d[i] + e[i] + f[i]

    def timed(kernel, reps=3):
        wp.launch(kernel, dim=n, inputs=arrs + [g, out], device="cpu")
        wp.synchronize()
        best = np.inf
        for _ in range(reps):
            t = time.perf_counter()
            wp.launch(kernel, dim=n, inputs=arrs + [g, out], device="cpu")
            wp.synchronize()
            best = min(best, time.perf_counter() - t)
        return best

    t_force = timed(hc._bridge_force_solved_kernel)
    t_copy = timed(copy_kernel)
    # the DEM step's path: one table (theta = 0, ratios up to 3), the same pairs at theta = 0
    bt = hc.bridge_table(0.0, 3.0, device="cpu")
    idx = wp.array(np.arange(n, dtype=np.int32), device="cpu")
    tr1, tr2, tgap, tv, _ = sample_table(args.samples, seed=2, thetas=(0.0,))
    keep = np.nonzero(tv / tr1 ** 3 >= 3e-4)[0]  # inside the table: no fallback solve in the timing
    trep = np.resize(keep, n)
    tab_args = [bt, idx] + [wp.array(a[trep].astype(np.float32), dtype=float, device="cpu") for a in (tr1, tr2, tgap, tv)] + [g, out]
    wp.launch(hc._bridge_force_kernel, dim=n, inputs=tab_args, device="cpu")
    t_table = np.inf
    for _ in range(3):
        t = time.perf_counter()
        wp.launch(hc._bridge_force_kernel, dim=n, inputs=tab_args, device="cpu")
        t_table = min(t_table, time.perf_counter() - t)
    tb = time.perf_counter()
    hc._TABLES.clear()
    hc.bridge_table(0.0, 3.0, device="cpu")
    t_build = time.perf_counter() - tb
    sr1, sr2, sgap, sv, sth = sample_table(args.samples)
    f_tab = hc.bridge_force(sr1, sr2, sgap, sv, sth, gamma, device="cpu")
    f_tref = reference_force(sr1, sr2, sgap, sv, sth, gamma)
    tab = _errors(f_tab, f_tref, sr1, sr2, sgap, sv, sth)
    inside = sv / sr1 ** 3 >= 3e-4
    tab_in = _errors(hc.bridge_force(sr1[inside], sr2[inside], sgap[inside], sv[inside], sth[inside], gamma, device="cpu"),
                     reference_force(sr1[inside], sr2[inside], sgap[inside], sv[inside], sth[inside], gamma),
                     sr1[inside], sr2[inside], sgap[inside], sv[inside], sth[inside])
    past = hc.bridge_force(sr1, sr2, sgap + 1.001 * (1 + sth / 2) * np.cbrt(sv), sv, sth, gamma, device="cpu")
    report = {
        "what": "kernels.cohesion.liquid_bridge_force (per-call solve: float32, fixed secant count) and "
                "bridge_force_tabulated (the DEM step's per-scene table) vs float64 bisection "
                "reference of the toroidal equations (tools/cohesion_accuracy.py)",
        "tabulated": {"range": {"radius_ratio": [1, 3], "contact_angle_rad": [0.0, 0.1, 0.2],
                                "volume_over_r1_cubed": [1e-6, 20.0], "gap_over_rupture_distance": [0, 0.999],
                                "note": "v < 3e-4 falls back to the per-call solve; theta > 0.2 rad has no table (per-call solve)"},
                      "all": tab, "table_volumes_only": tab_in,
                      "by_theta_max_relative_error": {
                          str(t): _errors(*[a[m] for a in (f_tab, f_tref, sr1, sr2, sgap, sv, sth)])["max_relative_error"]
                          for t in (0.0, 0.1, 0.2) for m in [sth == t]},
                      "equal_spheres_max_relative_error": _errors(*[a[sr2 == sr1] for a in (f_tab, f_tref, sr1, sr2, sgap, sv, sth)])["max_relative_error"],
                      "nonzero_past_rupture": int((past != 0).sum()),
                      "cpu_ns_per_evaluation": 1e9 * t_table / n,
                      "cpu_ns_per_evaluation_note": "theta = 0, pairs inside the table (no fallback), ratios 1..3",
                      "table_build_s_cpu_ratio_up_to_3": t_build,
                      "table_nodes": int(bt.force.shape[0] + 2 * bt.sat_lnv.shape[0])},
        "solved_range_and_errors_below": "per-call solve (liquid_bridge_force)",
        "command": "/tmp/venv/bin/python tools/cohesion_accuracy.py --samples %d --pairs %d" % (args.samples, n),
        "range": {"radius_ratio": [1, 3], "contact_angle_rad": [0, float(np.pi / 2)],
                  "volume_over_r1_cubed": [1e-6, 0.3], "gap_over_rupture_distance": [0, 0.999],
                  "fraction_at_contact": 0.2},
        "samples": int(args.samples),
        "samples_compared_relative": int(ok.sum()),
        "max_relative_error": float(rel.max()),
        "rms_relative_error": float(np.sqrt(np.mean(rel ** 2))),
        "p99_relative_error": float(np.percentile(rel, 99)),
        "max_error_over_2pi_gamma_rstar": float(absn.max()),
        "nan_or_inf": int((~np.isfinite(f_dev)).sum()),
        "worst_cases": [{"r2_over_r1": float(r2[j] / r1[j]), "theta": float(th[j]), "v_over_r1_cubed": float(v[j] / r1[j] ** 3),
                         "gap_over_sc": float(gap[j] / ((1 + th[j] / 2) * np.cbrt(v[j]))),
                         "f_ref_N": float(f_ref[j]), "f_dev_N": float(f_dev[j])} for j in worst],
        "cpu_pairs": n,
        "cpu_ns_per_evaluation": 1e9 * t_force / n,
        "cpu_ns_per_pair_load_store_only": 1e9 * t_copy / n,
        "reference_seconds": t_ref,
        "device": "cpu (single thread, LLVM), %s, %d cores visible" % (platform.machine(), os.cpu_count()),
        "warp": wp.config.version,
        "secant_steps": int(kc.SECANT_STEPS),
    }
    p = pathlib.Path(args.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
