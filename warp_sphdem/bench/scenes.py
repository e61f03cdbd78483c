"""The benchmark scenes: the ``poured`` packing (a loose random fill poured and settled by the DEM in a
walled tile, then tiled side by side), the ``lattice`` packing, the water block and the ground-collapse
geometry scaled up (``coupled``)."""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np


D = 0.003  # grain diameter and water spacing of every benchmark scene (m): the paper's 3 mm
PACKING = 1  # version of the tile pour (loose_random and its settle): part of the cache key


def make_sim(scene, device, numbering: str = "cell"):
    """A quiet Simulation of ``scene`` on ``device``, its particles numbered by ``numbering``
    (``scene.numbering``)."""
    from warp_sphdem.simulation import Simulation

    scene.scene.numbering = numbering
    return Simulation(scene, str(device), log=lambda m: None)


def loose_random(nx: int, ny: int, nz: int, d: float, rng, rounds: int = 12) -> np.ndarray:
    """Random sequential placement of spheres of diameter ``d`` in the box [0, nx d] x [0, ny d] x [0, nz d]:
    cells of size d hold at most one centre; each round proposes a uniform point in every empty cell and
    keeps those farther than d from every kept centre and from every proposal of higher rank (random) in
    the 26 neighbouring cells. Centres stay r = d / 2 from the box faces. Loose (solid fraction ~0.2)."""
    shape = (nx, ny, nz)
    pos = np.full(shape + (3,), np.nan)
    lo, hi = 0.5 * d, np.array([nx, ny, nz]) * d - 0.5 * d
    idx = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).astype(np.float64)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)]

    def shifted(arr, off, fill):
        out = np.full_like(arr, fill)
        src = tuple(slice(max(0, o), s + min(0, o)) for o, s in zip(off, shape))
        dst = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape))
        out[dst] = arr[src]
        return out

    for _ in range(rounds):
        empty = np.isnan(pos[..., 0])
        if not empty.any():
            break
        prop = np.clip((idx + rng.uniform(0.0, 1.0, idx.shape)) * d, lo, hi)
        prop[~empty] = np.nan
        rank = rng.uniform(0.0, 1.0, shape)
        rank[~empty] = -1.0
        ok = empty.copy()
        for off in offsets:
            kept = shifted(pos, off, np.nan)
            other = shifted(prop, off, np.nan)
            other_rank = shifted(rank, off, -1.0)
            with np.errstate(invalid="ignore"):
                ok &= ~(np.sum((prop - kept) ** 2, -1) < d * d)
                ok &= ~((np.sum((prop - other) ** 2, -1) < d * d) & (other_rank > rank))
        pos[ok] = prop[ok]
    pts = pos.reshape(-1, 3)
    return pts[~np.isnan(pts[:, 0])]


def _dem_modules(cohesion: bool) -> dict:
    return {"gravity": True, "dem": True, "rolling_friction": True, "cohesion": bool(cohesion)}


def _points_scene(data: dict, points_by_region: dict):
    """A Scene from ``data`` whose ``points`` regions get numpy arrays after validation (the validator
    walks a point list in Python, which millions of points make slow)."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    sc = from_dict(Scene, data, src="bench")
    for i, pts in points_by_region.items():
        sc.regions[i].points = np.asarray(pts, dtype=np.float64)
    return sc


def poured_tile(device: str, width: int = 32, height: int = 64, *, d: float = D, settle_time: float = 0.3,
                seed: int = 1, cache: Path | None = None, log=None) -> dict:
    """A random dense packing: :func:`loose_random` in a walled tile of ``width`` x ``width`` x ``height``
    cells of d, poured onto the floor by the DEM itself (``soil.settle_time``: the production pre-settle,
    at 6 DEM steps per contact time) and brought to rest. Returns ``points`` (N, 3), ``width_m``,
    ``bed_height_m`` (top of the highest grain), ``solid_fraction`` (below 80 % of the bed height, away
    from the floor), ``settle_max_speed`` (before rest) and ``settle_wall_s``. With ``cache`` (a folder),
    a tile settled before with the same parameters is read back, whichever code, device or Warp poured it:
    the benchmark needs a settled random packing, and its measured solid fraction and rest speed travel
    with it (a new ``PACKING`` version pours every tile again)."""
    key = hashlib.sha1(json.dumps([width, height, d, settle_time, seed, PACKING]).encode()).hexdigest()[:12]
    path = Path(cache) / f"poured-{width}x{height}-{key}.npz" if cache else None
    if path is not None and path.exists():
        z = np.load(path)
        return {k: (z[k] if k == "points" else float(z[k])) for k in z.files}
    from warp_sphdem.simulation import Simulation

    rng = np.random.default_rng(seed)
    pts = loose_random(width, width, height, d, rng)
    L = width * d
    # the fill numbered in its own order (x slowest): a tile's points keep the fill's order, so that a
    # case's scene.numbering alone decides how its grains are numbered
    data = {"scene": {"name": "bench-pour", "seed": seed, "numbering": "regions"}, "modules": _dem_modules(False),
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [L, L, height * d], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
            "soil": {"diameter": d, "settle_time": settle_time},
            "time": {"end": 1.0, "output_interval": 1.0, "dem_steps_per_contact": 6.0},
            "regions": [{"phase": "soil", "shape": "points", "points": [[0.5 * d, 0.5 * d, 0.5 * d]]}]}
    msgs = []
    t0 = time.perf_counter()
    sim = Simulation(_points_scene(data, {0: pts}), device, log=msgs.append)
    wall = time.perf_counter() - t0
    x = sim.soil.x.numpy()[: sim.soil.count].astype(np.float64)
    vmax = float("nan")
    for m in msgs:
        if "max speed" in m:
            try:
                vmax = float(m.split("max speed")[1].split("m/s")[0])
            except ValueError:
                pass
    top = float(x[:, 2].max() + 0.5 * d)
    zlo, zhi = 2.0 * d, 0.8 * top
    inner = (x[:, 2] > zlo) & (x[:, 2] < zhi)
    phi = float(inner.sum() * math.pi / 6.0 * d ** 3 / (L * L * (zhi - zlo))) if zhi > zlo else float("nan")
    out = dict(points=x, width_m=L, bed_height_m=top, solid_fraction=phi, settle_max_speed=vmax, settle_wall_s=wall,
               loose_count=float(len(pts)))
    if log:
        log(f"  poured tile {width}x{width}x{height} d: {len(x)} grains, bed {top * 1e3:.1f} mm, solid fraction "
            f"{phi:.3f}, settled in {wall:.1f} s (max speed {vmax:.3g} m/s before rest)")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **out)
        tmp.replace(path)
    return out


def tile_packing(tile: dict, n: int, aspect: float = 1.0) -> tuple[np.ndarray, int, int]:
    """Copies of a settled tile side by side (x, y) to about ``n`` grains, about ``aspect`` times as many
    along x as along y: (points, kx, ky). Grains that touched a side wall of the tile touch their neighbour
    copy's grains (centres r from each face)."""
    m = len(tile["points"])
    q = max(1.0, n / m)
    r = math.sqrt(q / aspect)
    # of the kx x ky near the aspect whose product is within 5 % of q, the nearest the aspect
    kx, ky = min(((max(1, round(q / b)), b) for b in range(max(1, int(r) - 2), int(r) + 3)),
                 key=lambda ab: (abs(ab[0] * ab[1] - q) > 0.05 * q, abs(ab[0] / ab[1] - aspect),
                                 abs(ab[0] * ab[1] - q)))
    W = float(tile["width_m"])
    p = tile["points"]
    parts = [p + np.array([i * W, j * W, 0.0]) for i in range(kx) for j in range(ky)]
    return np.concatenate(parts), kx, ky


def tile_for(n: int, device: str, cache, log, settle_time: float, height: int = 64) -> dict:
    """The poured tile for a target count: 32 x 32 cells (about 500 grains per cell layer of 64) from
    30,000 grains up, narrower below so that one tile is about n grains; ``height`` cells of loose fill."""
    if n >= 30_000 * height / 64:
        width = 32
    else:
        width = max(6, int(round(math.sqrt(n / (height * 0.486)))))
    return poured_tile(device, width, height, settle_time=settle_time, cache=cache, log=log)


def lattice_scene(n: int, cohesion: bool):
    """``lattice`` packing: a jittered cubic lattice at spacing 0.98 d in a closed box."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    s = 0.98 * D
    side = max(1, round(n ** (1.0 / 3.0)))
    L = side * s
    data = {"scene": {"name": f"bench-dem-lattice-{n}", "seed": 1}, "modules": _dem_modules(cohesion),
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [L, L, 1.5 * L], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
            "soil": {"diameter": D}, "time": {"end": 1.0, "output_interval": 1.0},
            "regions": [{"phase": "soil", "shape": "box", "lo": [0.0, 0.0, 0.0],
                         "hi": [L + 0.49 * s, L + 0.49 * s, L + 0.49 * s], "spacing": s, "jitter": 0.005}]}
    return from_dict(Scene, data, src="bench")


def poured_scene(points: np.ndarray, width: float, height: float, cohesion: bool, name: str):
    data = {"scene": {"name": name, "seed": 1}, "modules": _dem_modules(cohesion),
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [width[0], width[1], 1.5 * height],
                       "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
            "soil": {"diameter": D}, "time": {"end": 1.0, "output_interval": 1.0},
            "regions": [{"phase": "soil", "shape": "points", "points": [[0.5 * D, 0.5 * D, 0.5 * D]]}]}
    return _points_scene(data, {0: points})


def water_block_scene(n: int, tol: float = 1e-6):
    """A water block of about n particles (square footprint, height 2 x side) in a walled tank twice its
    length (room to slosh)."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    side = max(2, int(round((n / 2.0) ** (1.0 / 3.0))))
    L, H = side * D, 2 * side * D
    data = {"scene": {"name": f"bench-isph-{n}"}, "modules": {"sph": True},
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [2 * L, L, 1.5 * H], "walls": ["x-", "x+", "y-", "y+", "z-"]},
            "water": {"spacing": D, "ppe_tolerance": tol}, "time": {"end": 1.0, "output_interval": 0.01},
            "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [L, L, H]}]}
    return from_dict(Scene, data, src="bench")


# the ground-collapse box: 300 mm along x, 50 mm deep; its bed about 200 mm high (COUPLED_TILE_HEIGHT cells
# of loose fill settle to about 190 mm)
COUPLED_ASPECT = 6.0
COUPLED_TILE_HEIGHT = 128
COUPLED_EXTRA_SETTLE = 0.2  # s: the taller fill falls farther


def coupled_tile(n: int, device: str, cache, log, settle_time: float) -> dict:
    return tile_for(n // 2, device, cache, log, settle_time + COUPLED_EXTRA_SETTLE, height=COUPLED_TILE_HEIGHT)


def coupled_scene(n: int, tile: dict, gpu: bool):
    """The ground-collapse scene (its seed preset's physics: wet sand with liquid bridges, ISPH water,
    drag and buoyancy, the outlet open at t = 0) on a scaled-up floor: the poured tile (:func:`coupled_tile`)
    copied to about n / 2 grains (monodisperse, as the tile) on a floor 6 times as long as deep, as the
    scene's box, an outlet slot of 30 % of the length across the depth at the centre, as the scene's, pore
    water up to the top of the bed (the bed's measured porosity) and clear water above it to about n / 2
    water particles. Returns (scene, description)."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.config import to_dict
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.scene.schema import Scene

    pts, kx, ky = tile_packing(tile, n // 2, aspect=COUPLED_ASPECT)
    W = float(tile["width_m"])
    Lx, Ly = kx * W, ky * W
    hb = float(tile["bed_height_m"])
    eps = min(0.6, max(0.3, 1.0 - float(tile["solid_fraction"])))
    area = Lx * Ly
    pore = area * hb * eps / D ** 3
    hw = max(0.0, (n - len(pts) - pore) * D ** 3 / area)
    base = to_dict(load_scene("ground-collapse", resolution="seed", gpu=gpu).scene)
    base.pop("preset", None)
    base["scene"]["name"] = f"bench-coupled-{n}"
    base["scene"]["metrics"] = []
    top = hb + hw
    base["domain"]["hi"] = [Lx, Ly, max(1.5 * top, top + 0.05)]
    base["domain"]["outlet"] = {"shape": "rect", "center": [0.5 * Lx, 0.5 * Ly], "size": [0.3 * Lx, Ly],
                                "open_time": 0.0}
    base["soil"]["diameter_spread"] = 0.0
    base["soil"]["settle_time"] = 0.0
    # the slot drains the whole bed's water at once, and the water converging on it packs closer than at
    # rest (about 58 neighbours at 2.4 d): 80 entries overflow from 1e5 particles on, 128 leave room
    base["water"]["neighbor_capacity"] = 128
    regions = [{"phase": "soil", "shape": "points", "points": [[0.5 * D, 0.5 * D, 0.5 * D]]},
               {"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [Lx, Ly, hb], "porosity": eps}]
    if hw > 0.5 * D:
        regions.append({"phase": "water", "shape": "box", "lo": [0.0, 0.0, hb], "hi": [Lx, Ly, top]})
    base["regions"] = regions
    base["time"]["end"] = 1.0
    base["time"]["checkpoint_interval"] = 0.0
    sc = from_dict(Scene, base, src="bench")
    sc.regions[0].points = pts
    desc = (f"ground-collapse physics (seed preset), poured bed {hb * 1e3:.0f} mm deep ({kx} x {ky} tiles of "
            f"{W * 1e3:.0f} mm), floor {Lx:.3f} x {Ly:.3f} m, outlet 30 % of the length across the depth, open at "
            f"t = 0; pore water at porosity {eps:.3f} to the bed top, clear water {hw * 1e3:.0f} mm above")
    return sc, desc

