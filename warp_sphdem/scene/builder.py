"""Particle placement: fill the scene's regions with particles (host side, numpy, deterministic)."""

from __future__ import annotations

import math

import numpy as np

from warp_sphdem.scene.schema import Region

from warp_sphdem.scene.schema import Scene

__all__ = ["lattice", "fill_region", "porous_box", "cell_order", "build_phase", "reserve_count"]


def lattice(lo, hi, spacing: float, packing: str) -> np.ndarray:
    """Points of a cubic or hexagonal-close-packed lattice inside the box [lo, hi] (m); centres at least
    spacing/2 from the box faces so that spheres of diameter ``spacing`` fit inside."""
    lo = np.asarray(lo, dtype=np.float64) + 0.5 * spacing
    hi = np.asarray(hi, dtype=np.float64) - 0.5 * spacing
    if np.any(hi < lo - 1e-12):
        return np.zeros((0, 3))
    eps = 1e-9 * spacing
    if packing == "hcp":
        dy = spacing * np.sqrt(3.0) / 2.0
        dz = spacing * np.sqrt(6.0) / 3.0
        nz = int(np.floor((hi[2] - lo[2] + eps) / dz)) + 1
        pts = []
        for k in range(nz):
            # B layers sit over the hollows of the A layer below: the centroid of an A triangle, offset
            # (s/2, s sqrt(3)/6); any other offset puts spheres closer than s (at (0, s sqrt(3)/6) they
            # overlap by 13 % of s and the fill explodes on release)
            oy = (spacing * np.sqrt(3.0) / 6.0) if k % 2 else 0.0
            ox = 0.5 * spacing if k % 2 else 0.0
            ys = np.arange(lo[1] + oy, hi[1] + eps, dy)
            for jy, y in enumerate(ys):
                sx = ox + (0.5 * spacing if jy % 2 else 0.0)
                xs = np.arange(lo[0] + sx, hi[0] + eps, spacing)
                pts.append(np.stack([xs, np.full_like(xs, y), np.full_like(xs, lo[2] + k * dz)], axis=1))
        return np.concatenate(pts) if pts else np.zeros((0, 3))
    axes = [np.arange(lo[a], hi[a] + eps, spacing) for a in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([gi.ravel() for gi in g], axis=1)


def porous_box(r: Region, s: float, rng: np.random.Generator) -> np.ndarray:
    """Water in the pores of a box: a cubic lattice of about spacing ``s`` whose spacing is stretched per
    axis (by at most half a layer over the box) so that whole layers fill it, leaving no gap against the
    walls or the clear water above that would read as a free surface."""
    lo = np.asarray(r.lo, dtype=np.float64)
    hi = np.asarray(r.hi, dtype=np.float64)
    axes = []
    for a in range(3):
        n = max(1, int(round((hi[a] - lo[a]) / s)))
        sa = (hi[a] - lo[a]) / n
        axes.append(lo[a] + (np.arange(n) + 0.5) * sa)
    g = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([gi.ravel() for gi in g], axis=1)
    if r.jitter > 0.0 and len(pts):
        pts = pts + rng.uniform(-r.jitter, r.jitter, size=pts.shape) * s
    return pts


def fill_region(r: Region, spacing: float, rng: np.random.Generator) -> np.ndarray:
    s = r.spacing if r.spacing > 0.0 else spacing
    if r.phase == "water" and r.porosity < 1.0:
        s /= r.porosity ** (1.0 / 3.0)  # a water particle in the pores stands for the bulk volume m / (eps rho_f)
        if r.shape == "box" and r.packing == "cubic":
            return porous_box(r, s, rng)
    packing = "cubic" if r.packing == "random" else r.packing
    if r.shape == "points":
        return np.asarray(r.points, dtype=np.float64).reshape(-1, 3)
    if r.shape == "box":
        pts = lattice(r.lo, r.hi, s, packing)
    elif r.shape == "cylinder":
        c = np.asarray(r.center, dtype=np.float64)
        lo = c + np.array([-r.radius, -r.radius, 0.0])
        hi = c + np.array([r.radius, r.radius, r.height])
        pts = lattice(lo, hi, s, packing)
        rr = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])
        pts = pts[rr <= r.radius - 0.5 * s + 1e-9 * s]
    else:  # sphere
        c = np.asarray(r.center, dtype=np.float64)
        pts = lattice(c - r.radius, c + r.radius, s, packing)
        pts = pts[np.linalg.norm(pts - c, axis=1) <= r.radius - 0.5 * s + 1e-9 * s]
    jitter = r.jitter if r.packing != "random" else max(r.jitter, 0.1)
    if jitter > 0.0 and len(pts):
        pts = pts + rng.uniform(-jitter, jitter, size=pts.shape) * s
    return pts


def cell_order(x: np.ndarray, lo, cell: float) -> np.ndarray:
    """The permutation that numbers the positions ``x`` in cell order: cubes of ``cell`` m from ``lo``, z
    slowest and x fastest, as the neighbour grids sort them; stable within a cell."""
    c = np.floor((np.asarray(x, np.float64) - np.asarray(lo, np.float64)) / cell).astype(np.int64)
    c -= c.min(axis=0)
    dims = c.max(axis=0) + 1
    return np.argsort((c[:, 2] * dims[1] + c[:, 1]) * dims[0] + c[:, 0], kind="stable")


def _join(parts: list, n: int, tail: tuple) -> np.ndarray:
    return np.concatenate(parts) if n else np.zeros((0,) + tail)


def build_phase(scene: Scene, phase: str) -> dict:
    """Positions, velocities, radii and per-particle region attributes of one phase, as numpy arrays;
    ``porosity`` the nominal porosity of each particle's region (float64), ``reserve`` the number of
    ``water.supply`` reserve particles at the end (inactive)."""
    rng = np.random.default_rng(scene.scene.seed + (0 if phase == "soil" else 7919))
    xs, vs, sat, fixed, nom = [], [], [], [], []
    spacing = scene.phase_spacing(phase)
    for r in scene.regions:
        if r.phase != phase:
            continue
        p = fill_region(r, spacing, rng)
        xs.append(p)
        vs.append(np.broadcast_to(np.asarray(r.velocity, dtype=np.float64), p.shape))
        sat.append(np.full(len(p), r.saturation))
        fixed.append(np.full(len(p), 1 if r.fixed else 0))
        nom.append(np.full(len(p), r.porosity))
    n = sum(len(p) for p in xs)
    x, v, sat, fixed, nom = (_join(a, n, w) for a, w in ((xs, (3,)), (vs, (3,)), (sat, ()), (fixed, ()), (nom, ())))
    if phase == "soil":
        d = scene.soil.diameter
        spread = scene.soil.diameter_spread
        radius = 0.5 * d * (1.0 + (rng.uniform(-spread, spread, n) if spread > 0 else np.zeros(n)))
    else:
        radius = np.full(n, 0.5 * scene.water.spacing)
    # numbered in cell order (scene.numbering): a grain's partners then sit in nearby rows, so the contact
    # kernel's gathers of their positions, velocities and spins hit the cache (bench/NOTES.md, "Particle
    # order"); ``id`` keeps each particle's place in the regions' order
    ids = np.arange(n, dtype=np.int32)
    if n and scene.scene.numbering == "cell":
        order = cell_order(x, scene.domain.lo, spacing)
        x, v, radius, ids, sat, fixed, nom = (a[order] for a in (x, v, radius, ids, sat, fixed, nom))
    active = np.ones(n, np.int32)
    k = reserve_count(scene) if phase == "water" else 0
    if k:
        # the supply's reserve (warp_sphdem.solvers.supply): inactive particles parked under the floor, after the
        # regions' particles so that those keep their indices
        park = np.array([0.5 * (scene.domain.lo[0] + scene.domain.hi[0]), 0.5 * (scene.domain.lo[1] + scene.domain.hi[1]),
                         scene.domain.lo[2] - 4.0 * scene.water.spacing])
        x = np.concatenate([x, np.broadcast_to(park, (k, 3))])
        v = np.concatenate([v, np.zeros((k, 3))])
        radius = np.concatenate([radius, np.full(k, 0.5 * scene.water.spacing)])
        sat, fixed = np.concatenate([sat, np.zeros(k)]), np.concatenate([fixed, np.zeros(k)])
        nom = np.concatenate([nom, np.ones(k)])
        ids = np.concatenate([ids, np.arange(n, n + k, dtype=np.int32)])
        active = np.concatenate([active, np.zeros(k, np.int32)])
        n += k
    return dict(
        position=x.astype(np.float32),
        velocity=v.astype(np.float32),
        radius=radius.astype(np.float32),
        saturation=sat.astype(np.float32),
        fixed=fixed.astype(np.int32),
        id=ids,
        active=active,
        porosity=nom,
        reserve=k,
    )


def reserve_count(scene: Scene) -> int:
    """Water particles of the supply's reserve: water.supply.reserve (m^3) in particles of d^3 of water
    (the mass of every water particle of a region before the pore-water fit: rho_f d^3)."""
    su = scene.water.supply
    if not su.enabled or su.reserve <= 0.0:
        return 0
    return int(math.ceil(su.reserve / scene.water.spacing ** 3 - 1e-9))
