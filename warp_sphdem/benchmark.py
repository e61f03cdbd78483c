"""``warp-sphdem bench``: throughput of the production step on one device, written to
``bench/results/<card>.json``.

Every case builds a scene, lets ``Simulation.advance`` compile and (on CUDA) capture the step, then times
whole chunks of steps until a wall-time target is reached; set-up, compilation and output are reported
apart from the steady-state time. Groups (``--only``):

- ``dem``: the DEM alone, every feature on (tangential history, rotation, rolling friction, walls), dry
  and with liquid-bridge cohesion, on two packings: ``poured`` (a random loose fill poured onto the floor
  of a walled tile and settled by the DEM itself, then tiled side by side; see :func:`poured_tile`) and
  ``lattice`` (a jittered cubic lattice at 0.98 d, every grain pressed against its six lattice
  neighbours). Rows report contacts and neighbour-list entries per grain.
- ``isph``: a water block in a walled tank (PPE at the validation tolerance 1e-6).
- ``coupled``: the ground-collapse geometry scaled up: a poured bed over a floor opening of 30 % of the
  width, pore water to the top of the bed and a clear water layer above, about half soil, half water.
- ``main``: the ground-collapse scene as ``warp-sphdem run`` runs it (outputs on): once in this process
  with the time in the steps and in the outputs apart and a per-kernel profile, once end to end as a
  separate ``warp-sphdem run`` process.
- ``compile``: every kernel module built for the device at once (the one-off cost that the kernel cache
  then saves).
- ``memory``: the largest one-phase scene that fits the device (or the bytes per particle, free memory
  and count that show why a target count does not).
- ``ncu``: Nsight Compute over a short run of each of DEM, ISPH and coupled (CUDA with ``ncu`` only):
  measured DRAM bytes and time per kernel, the roofline fraction against the measured copy bandwidth.

Rows hold ``name``, ``particles``, ``particle_steps_per_s``, ``bytes_per_particle`` (device bytes of the
simulation per particle), ``commit``, ``date`` and what each case measures. The file keeps the rows of
earlier runs on the same card whose names this run does not measure (each row carries its own date and
commit); ``--fresh`` starts it anew.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "card_name", "git_commit", "copy_bandwidth", "poured_tile", "tile_packing", "parse_ncu_csv",
           "ncu_summary", "GROUPS"]

GROUPS = ("compile", "dem", "isph", "coupled", "main", "memory", "ncu")
DEFAULT_GROUPS = ("dem", "isph", "coupled", "main")
D = 0.003  # grain diameter and water spacing of every benchmark scene (m): the paper's 3 mm

ROOT = Path(__file__).resolve().parents[1]


# ---- identification -----------------------------------------------------------------------------------

def card_name(device) -> str:
    """``cpu`` or the GPU's name with spaces as ``_`` (the results file's stem)."""
    return "cpu" if not device.is_cuda else device.name.replace(" ", "_")


def git_commit() -> str:
    """The commit of the source tree: ``WARP_SPHDEM_COMMIT`` if set, else ``git rev-parse`` of the tree
    this package was imported from (``+dirty`` when tracked files differ), else ``unknown``."""
    env = os.environ.get("WARP_SPHDEM_COMMIT", "").strip()
    if env:
        return env
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ---- timing helpers -----------------------------------------------------------------------------------

def _sync(device):
    import warp as wp

    wp.synchronize_device(device)


def copy_bandwidth(device) -> float:
    """Device copy bandwidth in bytes/s (bytes read + written), best of 10 ``wp.copy`` of a float32 array
    (256 MiB on CUDA, 32 MiB on the CPU)."""
    import warp as wp

    n = (1 << 26) if device.is_cuda else (1 << 23)
    a = wp.zeros(n, dtype=float, device=device)
    b = wp.zeros(n, dtype=float, device=device)
    wp.copy(b, a)
    _sync(device)
    best = float("inf")
    for _ in range(10):
        t0 = time.perf_counter()
        wp.copy(b, a)
        _sync(device)
        best = min(best, time.perf_counter() - t0)
    return 2.0 * 4.0 * n / best


def time_steps(sim, seconds: float, chunk: int | None = None, min_chunks: int = 1) -> dict:
    """Warm-up then steady-state timing of ``sim.advance``: the first chunk compiles the kernels and (on
    CUDA) captures the graph, then chunks are timed until ``seconds`` of wall time have passed (at least
    ``min_chunks``). A chunk is ``chunk`` steps (default ``time.guard_interval``; even: the DEM contact
    slots are double buffered), each followed by the guard check as ``run_until`` does it."""
    chunk = max(2, int(chunk or sim.scene.time.guard_interval))
    chunk -= chunk % 2
    t0 = time.perf_counter()
    sim.advance(chunk)
    _sync(sim.device)
    first = time.perf_counter() - t0
    for s in sim.solvers.values():  # solver statistics (CG iterations) over the timed steps only
        if hasattr(s, "reset_stats"):
            s.reset_stats()
    steps = 0
    t0 = time.perf_counter()
    wall = 0.0
    while steps < min_chunks * chunk or wall < seconds:
        sim.advance(chunk)
        steps += chunk
        trip = sim.check_guard()  # one host synchronisation per chunk, as a run has
        wall = time.perf_counter() - t0
        if trip is not None:
            break
    step_s = wall / steps
    return dict(steps=steps, wall_s=wall, step_s=step_s, dt=sim.dt, sim_time_s=steps * sim.dt,
                wall_s_per_sim_s=wall / (steps * sim.dt), first_chunk_s=first, chunk_steps=chunk,
                compile_capture_s=max(0.0, first - chunk * step_s), graph=bool(sim.use_graph),
                diverged=trip is not None)


def _kernel_module_map() -> dict:
    """{kernel key: module} for the kernels defined at module level in ``warp_sphdem.kernels``."""
    import importlib
    import pkgutil

    import warp_sphdem.kernels as pkg

    out = {}
    for info in pkgutil.walk_packages(pkg.__path__, prefix="warp_sphdem.kernels."):
        try:
            mod = importlib.import_module(info.name)
        except Exception:
            continue
        short = info.name.removeprefix("warp_sphdem.kernels.")
        for obj in vars(mod).values():
            key = getattr(obj, "key", None)
            if isinstance(key, str) and hasattr(obj, "module") and hasattr(obj, "adj"):
                out.setdefault(key, short)
    return out


def kernel_label(cuda_name: str) -> str:
    """A CUDA function name of a Warp kernel (``<key>_<hash>_cuda_kernel_forward``) without its suffixes."""
    name = cuda_name.removesuffix("_cuda_kernel_forward").removesuffix("_cuda_kernel_backward")
    head, _, tail = name.rpartition("_")
    if head and len(tail) >= 7 and all(c in "0123456789abcdef" for c in tail):
        name = head
    return name


def kernel_profile(sim, steps: int = 2, top: int = 24) -> dict:
    """GPU time per kernel over ``steps`` eager outer steps (Warp's CUDA activity timing; the solvers'
    own graphs off meanwhile, so launch gaps of a captured graph are not in these times), grouped also by
    the kernel module: ``{"kernels": {label: {ms_per_step, calls_per_step, module}}, "modules": {module:
    share}}``. Empty on the CPU."""
    import warp as wp

    if not sim.device.is_cuda:
        return {}
    graphs = [(s, s.use_graph) for s in sim.solvers.values() if getattr(s, "use_graph", False)]
    for s, _ in graphs:
        s.use_graph = False
    try:
        _sync(sim.device)
        wp.timing_begin()
        for _ in range(steps):
            sim.step()
        res = wp.timing_end()
    finally:
        for s, flag in graphs:
            s.use_graph = flag
    mods = _kernel_module_map()
    agg: dict = {}
    for r in res:
        label = kernel_label(r.name)
        a = agg.setdefault(label, [0.0, 0])
        a[0] += r.elapsed
        a[1] += 1
    total = sum(v[0] for v in agg.values()) or 1.0
    by_mod: dict = {}
    kernels = {}
    for label, (ms, calls) in sorted(agg.items(), key=lambda kv: -kv[1][0]):
        key = label.split("__locals__")[0]
        mod = mods.get(label) or mods.get(key) or ("solvers.dem.contact" if "contact" in key else "other")
        by_mod[mod] = by_mod.get(mod, 0.0) + ms / total
        if len(kernels) < top:
            kernels[label] = dict(ms_per_step=ms / steps, calls_per_step=calls / steps, module=mod)
    return dict(gpu_ms_per_step=total / steps, kernels=kernels,
                modules=dict(sorted(by_mod.items(), key=lambda kv: -kv[1])))


# ---- packings -----------------------------------------------------------------------------------------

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
    a tile settled before with the same parameters and code is read back."""
    key = hashlib.sha1(json.dumps([width, height, d, settle_time, seed, git_commit()]).encode()).hexdigest()[:12]
    path = Path(cache) / f"poured-{width}x{height}-{key}.npz" if cache else None
    if path is not None and path.exists():
        z = np.load(path)
        return {k: (z[k] if k == "points" else float(z[k])) for k in z.files}
    from warp_sphdem.simulation import Simulation

    rng = np.random.default_rng(seed)
    pts = loose_random(width, width, height, d, rng)
    L = width * d
    data = {"scene": {"name": "bench-pour", "seed": seed}, "modules": _dem_modules(False),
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


# ---- cases --------------------------------------------------------------------------------------------

class Bench:
    def __init__(self, device, out: Path, command: str, seconds: float, cache: Path | None, fresh: bool,
                 settle_time: float, quiet: bool = False):
        import warp as wp

        self.device = device
        self.gpu = device.is_cuda
        self.seconds = seconds
        self.cache = cache
        self.settle_time = settle_time
        self.chunk = None
        self.quiet = quiet
        self.commit = git_commit()
        self.path = Path(out) / f"{card_name(device)}.json"
        self.bw = copy_bandwidth(device)
        self.rows: list[dict] = []
        self.kept: list[dict] = []
        if not fresh and self.path.exists():
            try:
                old = json.loads(self.path.read_text())
                if old.get("device_name") == device.name:
                    self.kept = list(old.get("results", []))
            except (OSError, ValueError):
                self.kept = []
        self.head = dict(device=str(device), device_name=device.name, warp_version=wp.__version__,
                         copy_bandwidth_bytes_per_s=self.bw, date=_now(), command=command)
        self.say(f"device {device} ({device.name}), Warp {wp.__version__}, copy bandwidth {self.bw / 1e9:.1f} GB/s, "
                 f"commit {self.commit}")

    def say(self, msg: str):
        if not self.quiet:
            print(msg, flush=True)

    def add(self, row: dict):
        row.setdefault("commit", self.commit)
        row.setdefault("date", _now())
        row.setdefault("device", str(self.device))
        self.rows.append(row)
        self.save()
        pss = row.get("particle_steps_per_s")
        extra = f", {row['wall_s_per_sim_s']:.3g} wall s per sim s" if row.get("wall_s_per_sim_s") else ""
        self.say(f"  {row['name']}: {row.get('particles', 0)} particles, "
                 + (f"{pss:.3e} particle-steps/s" if pss else "-") + extra
                 + (f"  ERROR {row['error']}" if row.get("error") else ""))

    def save(self):
        """Rewrites the results file (after every row: a run cut short keeps what it measured)."""
        names = {r["name"] for r in self.rows}
        doc = dict(self.head, results=[r for r in self.kept if r.get("name") not in names] + self.rows)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=1, default=_json_default) + "\n")
        tmp.replace(self.path)

    def guarded(self, name: str, fn, *args, **kw):
        """Runs a case; a failure becomes a row with its error (the next cases still run)."""
        import gc

        try:
            return fn(*args, **kw)
        except Exception as e:  # noqa: BLE001 - a benchmark row records any failure
            msg = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"[:400]
            self.add(dict(name=name, particles=kw.get("n") or (args[0] if args and isinstance(args[0], int) else 0),
                          particle_steps_per_s=None, bytes_per_particle=None, error=msg))
            return None
        finally:
            gc.collect()

    # -- generic timing of a built simulation
    def measure(self, name: str, build, *, extra=None, profile: bool = False, chunk: int | None = None) -> dict:
        free_before = self.device.free_memory if self.gpu else None
        t0 = time.perf_counter()
        sim = build()
        setup = time.perf_counter() - t0
        free0 = self.device.free_memory if self.gpu else None
        st = time_steps(sim, self.seconds, chunk or self.chunk)
        n = sum(sim.particle_counts().values())
        row = dict(name=name, particles=int(n), particle_counts=sim.particle_counts(),
                   particle_steps_per_s=n * st["steps"] / st["wall_s"],
                   bytes_per_particle=sim.device_bytes() / max(n, 1), setup_s=setup, **st)
        if free0 is not None:
            # what the card's free memory fell by while the scene was built (Warp's allocator included)
            row["device_free_bytes"] = int(free0)
            row["device_allocated_bytes"] = int(free_before - free0)
        for k, s in sim.solvers.items():
            stats = s.stats() if hasattr(s, "stats") else {}
            if stats:
                row[f"{k}_stats"] = {a: b for a, b in stats.items() if isinstance(b, (int, float, str, bool))}
        if sim.substeps > 1:
            row["dem_substeps"] = sim.substeps
        if extra:
            row.update(extra(sim))
        if profile and self.gpu:
            row["kernel_profile"] = kernel_profile(sim, 2)
        del sim
        return row

    # -- DEM
    def dem(self, sizes, packings=("poured", "lattice")):
        for packing in packings:
            for n in sizes:
                for cohesion in (False, True):
                    name = f"dem-{packing}-{'cohesion' if cohesion else 'dry'}-{n}"
                    self.guarded(name, self._dem_one, n, packing, cohesion, name)

    def _dem_one(self, n, packing, cohesion, name):
        def extra(sim):
            dem = sim.solvers["soil"]
            cnt = dem.contact_counts()
            lens = dem.list_lengths()
            # contacts: the pairs holding contact history (with cohesion also bridged pairs apart) plus the
            # walls touched, per grain; list entries: the Verlet-list candidates per grain
            return dict(contacts_per_grain=float(cnt.mean()), list_entries_per_grain=float(lens.mean()),
                        list_entries_max=int(lens.max()), contact_capacity=int(sim.scene.soil.contact_capacity),
                        neighbor_skin_d=float(sim.scene.soil.neighbor_skin))

        info = {}
        if packing == "poured":
            tile = tile_for(n, str(self.device), self.cache, self.say, self.settle_time)
            pts, kx, ky = tile_packing(tile, n)
            W = float(tile["width_m"])
            info = dict(packing="poured", packing_detail=(
                f"random loose fill poured and settled in a walled {W * 1e3:.0f} mm tile "
                f"({len(tile['points'])} grains, bed {tile['bed_height_m'] * 1e3:.1f} mm), {kx} x {ky} tiles"),
                tile_solid_fraction=tile["solid_fraction"], tile_settle_max_speed=tile["settle_max_speed"],
                tile_settle_time_s=self.settle_time)

            def build():
                return _sim(poured_scene(pts, (kx * W, ky * W), tile["bed_height_m"], cohesion, name), self.device)
        else:
            info = dict(packing="lattice", packing_detail="jittered cubic lattice at 0.98 d in a closed box")

            def build():
                return _sim(lattice_scene(n, cohesion), self.device)
        row = self.measure(name, build, extra=extra, profile=(n >= 1_000_000))
        row.update(info, cohesion=cohesion)
        self.add(row)

    # -- ISPH
    def isph(self, sizes):
        for n in sizes:
            name = f"isph-block-{n}"
            self.guarded(name, self._isph_one, n, name)

    def _isph_one(self, n, name):
        def build():
            sim = _sim(water_block_scene(n), self.device)
            return sim

        def extra(sim):
            w = sim.solvers["water"]
            return dict(cg_tolerance=float(sim.scene.water.ppe_tolerance), wall_particles=int(getattr(w, "n_wall", 0)))

        row = self.measure(name, build, extra=extra, profile=(n >= 1_000_000))
        row["scene"] = "water block 1 x 1 x 2 in a walled tank twice its length, d = 3 mm"
        self.add(row)

    # -- coupled
    def coupled(self, sizes):
        for n in sizes:
            name = f"coupled-ground-collapse-scaled-{n}"
            self.guarded(name, self._coupled_one, n, name)

    def _coupled_one(self, n, name):
        tile = coupled_tile(n, str(self.device), self.cache, self.say, self.settle_time)
        sc, desc = coupled_scene(n, tile, self.gpu)
        row = self.measure(name, lambda: _sim(sc, self.device), profile=(n >= 1_000_000))
        row.update(scene=desc, packing="poured", tile_solid_fraction=tile["solid_fraction"],
                   tile_settle_max_speed=tile["settle_max_speed"],
                   tile_settle_time_s=self.settle_time + COUPLED_EXTRA_SETTLE)
        self.add(row)

    # -- the main job
    def main_job(self, resolution: str, end_time: float, scene: str = "ground-collapse"):
        self.guarded(f"main-{scene}-{resolution}-steps", self._main_inprocess, scene, resolution, end_time)
        self.guarded(f"main-{scene}-{resolution}-cli", self._main_cli, scene, resolution, end_time)

    def _main_inprocess(self, scene, resolution, end_time):
        """The run loop of ``warp-sphdem run`` (frames at the scene's output interval, the metrics, the
        guard at its interval, a checkpoint at the end) with the time in the steps and in the outputs apart."""
        from warp_sphdem.io.checkpoint import save_checkpoint
        from warp_sphdem.io.frames import FrameWriter
        from warp_sphdem.metrics.registry import make_metrics
        from warp_sphdem.scene.loading import load_scene

        name = f"main-{scene}-{resolution}-steps"
        tmp = Path(tempfile.mkdtemp(prefix="bench-main-"))
        try:
            t0 = time.perf_counter()
            sc = load_scene(scene, resolution=resolution, gpu=self.gpu, end_time=end_time).scene
            t_load = time.perf_counter() - t0
            t0 = time.perf_counter()
            sim = _sim(sc, self.device)
            t_sim = time.perf_counter() - t0
            t0 = time.perf_counter()
            metrics = make_metrics(sim)
            needs = set(sc.output.fields) | {n for m in metrics for n in getattr(m, "needs", ())}
            frames = FrameWriter(tmp / "frames.h5", sc.scene.name)
            t_metrics = time.perf_counter() - t0
            per_frame = max(1, int(round(sc.time.output_interval / sim.dt)))
            out_s = 0.0

            def on_frame():
                nonlocal out_s
                t = time.perf_counter()
                f = sim.frame_fields(sorted(needs))
                for m in metrics:
                    m.frame(sim, f)
                keep = needs | {"active"}
                frames.write(sim.time, sim.step_count, {ph: {k: v for k, v in d.items() if k in keep}
                                                        for ph, d in f.items()})
                out_s += time.perf_counter() - t

            on_frame()
            step_times = []
            while sim.time < sc.time.end - 0.5 * sim.dt:
                target = min(sc.time.end, (sim.step_count + per_frame - sim.step_count % per_frame) * sim.dt)
                t = time.perf_counter()
                sim.run_until(target)
                _sync(sim.device)
                step_times.append((time.perf_counter() - t, per_frame))
                on_frame()
            t = time.perf_counter()
            save_checkpoint(sim, tmp / "checkpoint.h5")
            ck = time.perf_counter() - t
            first = step_times[0][0] if step_times else 0.0
            rest = step_times[1:]
            steady_steps = sum(k for _, k in rest)
            steady_wall = sum(w for w, _ in rest)
            step_s = steady_wall / steady_steps if steady_steps else float("nan")
            n = sum(sim.particle_counts().values())
            steps_total = sim.step_count
            row = dict(name=name, scene=scene, resolution=resolution, particles=int(n),
                       particle_counts=sim.particle_counts(), dt=sim.dt, dem_substeps=sim.substeps,
                       end_time_s=sc.time.end, steps=steps_total, frames=frames.count,
                       particle_steps_per_s=n / step_s if steady_steps else None,
                       bytes_per_particle=sim.device_bytes() / max(n, 1),
                       wall_s_per_sim_s=steady_wall / (steady_steps * sim.dt) if steady_steps else None,
                       wall_s_per_sim_s_with_outputs=steady_wall / (steady_steps * sim.dt) + out_s / sim.time
                       if steady_steps else None,
                       load_scene_s=t_load, setup_s=t_sim, metrics_setup_s=t_metrics,
                       first_frame_interval_s=first, compile_capture_s=max(0.0, first - per_frame * step_s)
                       if steady_steps else None,
                       steps_wall_s=sum(w for w, _ in step_times), output_wall_s=out_s,
                       output_s_per_frame=out_s / max(frames.count, 1), checkpoint_s=ck,
                       frames_h5_bytes=(tmp / "frames.h5").stat().st_size,
                       total_wall_s=t_load + t_sim + t_metrics + sum(w for w, _ in step_times) + out_s + ck,
                       graph=bool(sim.use_graph))
            for k, s in sim.solvers.items():
                stats = s.stats() if hasattr(s, "stats") else {}
                if stats:
                    row[f"{k}_stats"] = {a: b for a, b in stats.items() if isinstance(b, (int, float, str, bool))}
            if self.gpu:
                row["kernel_profile"] = kernel_profile(sim, 2)
            del sim
            self.add(row)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _main_cli(self, scene, resolution, end_time):
        name = f"main-{scene}-{resolution}-cli"
        tmp = Path(tempfile.mkdtemp(prefix="bench-cli-"))
        try:
            cmd = [sys.executable, "-m", "warp_sphdem", "run", scene, "--resolution", resolution, "--end-time",
                   f"{end_time:g}", "--device", str(self.device), "--out", str(tmp / "run"), "--quiet"]
            env = dict(os.environ)
            env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(tmp))
            wall = time.perf_counter() - t0
            summ = {}
            if (tmp / "run" / "summary.json").exists():
                summ = json.loads((tmp / "run" / "summary.json").read_text())
            n = sum((summ.get("particles") or {}).values())
            run_wall = summ.get("wall_time")
            sim_t = summ.get("sim_time") or 0.0
            row = dict(name=name, scene=scene, resolution=resolution, particles=int(n), exit_code=p.returncode,
                       command="warp-sphdem " + " ".join(cmd[3:]), process_wall_s=wall, run_loop_wall_s=run_wall,
                       outside_run_loop_s=wall - run_wall if run_wall else None, sim_time_s=sim_t,
                       steps=summ.get("steps"), frames=summ.get("frames"),
                       end_to_end_wall_s_per_sim_s=wall / sim_t if sim_t else None,
                       # the run loop of `warp-sphdem run`: steps, guard checks, frames and metrics
                       wall_s_per_sim_s=run_wall / sim_t if (run_wall and sim_t) else None,
                       particle_steps_per_s=summ.get("particle_steps_per_s"),
                       bytes_per_particle=(summ.get("device_bytes") or 0) / max(n, 1) if n else None,
                       kernel_cache="warm: compiled by the in-process case before it",
                       status=summ.get("status"), stderr_tail=p.stderr[-400:] if p.returncode else "")
            self.add(row)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    # -- compilation
    def compile(self):
        self.guarded("compile", self._compile)

    def _compile(self):
        """Every kernel module compiled for the device at once (Warp's parallel module build where it has
        one), timed: the one-off cost that later cases then load from the kernel cache. The factory-made
        kernels (the contact kernel) are those that the solvers of a small coupled scene build."""
        import importlib
        import pkgutil

        import warp as wp

        import warp_sphdem.kernels as pkg
        from warp_sphdem.scene.loading import load_scene

        for info in pkgutil.walk_packages(pkg.__path__, prefix="warp_sphdem.kernels."):
            mod = importlib.import_module(info.name)
            factory = getattr(mod, "contact_forces_kernel", None)
            if callable(factory) and not hasattr(factory, "module"):
                factory()  # the factory's default kernel joins the parallel build
        workers = os.cpu_count() or 1
        t0 = time.perf_counter()
        try:
            wp.force_load(device=self.device, max_workers=workers)
        except TypeError:  # a Warp without parallel module builds
            workers = 1
            wp.force_load(device=self.device)
        wall = time.perf_counter() - t0
        # then what building and stepping small scenes still compiles (kernels made for a scene's options)
        t0 = time.perf_counter()
        for scene in ("ground-collapse", "dam-break"):
            sim = _sim(load_scene(scene, resolution="ci", gpu=self.gpu).scene, self.device)
            sim.advance(2)
            _sync(self.device)
        rest = time.perf_counter() - t0
        self.add(dict(name="compile", particles=0, particle_steps_per_s=None, bytes_per_particle=None,
                      compile_wall_s=wall, workers=workers, small_scenes_s=rest, compile_total_s=wall + rest,
                      note="every imported kernel module built for this device in parallel, then two ci scenes "
                           "built and stepped (their scene-specific kernels); near 0 where the kernel cache held "
                           "them"))

    # -- memory
    def memory(self, target: int = 100_000_000):
        """The largest DEM (poured) and ISPH scenes that fit: bytes per particle measured at 1e6 (CUDA) or
        1e4 (CPU), then 90 % of the free memory at that rate, or ``target`` if that fits; a few steps timed
        at that size."""
        small = 1_000_000 if self.gpu else 10_000
        for kind in ("dem", "isph"):
            self.guarded(f"memory-{kind}", self._memory_one, kind, small, target)

    def _memory_build(self, kind, n):
        if kind == "dem":
            tile = tile_for(n, str(self.device), self.cache, self.say, self.settle_time)
            pts, kx, ky = tile_packing(tile, n)
            W = float(tile["width_m"])
            return lambda: _sim(poured_scene(pts, (kx * W, ky * W), tile["bed_height_m"], True, f"mem-{n}"),
                                self.device)
        return lambda: _sim(water_block_scene(n), self.device)

    def _memory_one(self, kind, small, target):
        import gc

        import warp as wp

        sim = self._memory_build(kind, small)()
        n_small = sum(sim.particle_counts().values())
        bpp = sim.device_bytes() / n_small
        sim.advance(2)
        _sync(self.device)
        del sim
        gc.collect()
        _sync(self.device)
        free = self.device.free_memory if self.gpu else None
        total = self.device.total_memory if self.gpu else None
        fit = int(0.9 * free / bpp) if free else 4 * small
        n_try = min(target, fit)
        note = (f"{target:.0e} particles need {target * bpp / 1e9:.1f} GB at {bpp:.0f} B/particle "
                f"(measured at {n_small}); {free / 1e9:.1f} GB free" if free else "CPU: bytes per particle only")
        self.say(f"  memory {kind}: {bpp:.0f} B/particle, trying {n_try:.3e} ({note})")
        seconds, self.seconds = self.seconds, 0.0
        try:
            row = self.measure(f"memory-{kind}", self._memory_build(kind, n_try), chunk=4)
        finally:
            self.seconds = seconds
        row.update(kind=kind, target_particles=target, target_fits=bool(free and target * bpp <= 0.9 * free),
                   bytes_per_particle_small=bpp, small_particles=n_small, free_bytes_before=free,
                   total_bytes=total, note=note, packing="poured" if kind == "dem" else None)
        self.add(row)
        wp.synchronize_device(self.device)

    # -- Nsight Compute
    def ncu(self, n: int, steps: int = 2, launch_count: int = 3000):
        exe = shutil.which("ncu")
        if not self.gpu or exe is None:
            self.add(dict(name="ncu", particles=0, particle_steps_per_s=None, bytes_per_particle=None,
                          error="needs a CUDA device and ncu on PATH"))
            return
        for kind in ("dem", "isph", "coupled"):
            self.guarded(f"ncu-{kind}-{n}", self._ncu_one, exe, kind, n, steps, launch_count)

    def _ncu_one(self, exe, kind, n, steps, launch_count):
        name = f"ncu-{kind}-{n}"
        tmp = Path(tempfile.mkdtemp(prefix="bench-ncu-"))
        try:
            env = dict(os.environ)
            env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
            target = [sys.executable, "-m", "warp_sphdem.benchmark", "--target", kind, "--n", str(n), "--steps",
                      str(steps), "--device", str(self.device), "--settle-time", str(self.settle_time)] + (
                ["--cache", str(self.cache)] if self.cache else [])
            # the same run without the profiler first: compiles the kernels into the cache and times the
            # steps that the profiler then sees
            t0 = time.perf_counter()
            warm = subprocess.run(target, capture_output=True, text=True, env=env)
            warm_s = time.perf_counter() - t0
            if warm.returncode != 0:
                raise RuntimeError(f"target run failed: {warm.stderr.strip().splitlines()[-1:]}")
            info = json.loads(warm.stdout.strip().splitlines()[-1])
            csv_path = tmp / "ncu.csv"
            # clocks as the application runs them (the copy bandwidth is measured so too), caches flushed
            # before each kernel (ncu's default): each kernel's bytes as if it ran alone
            cmd = [exe, "--csv", "--print-units", "base", "--profile-from-start", "off", "--clock-control", "none",
                   "--metrics", "gpu__time_duration.sum,dram__bytes_read.sum,dram__bytes_write.sum",
                   "--launch-count", str(launch_count), "--log-file", str(csv_path)] + target
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, env=env)
            ncu_s = time.perf_counter() - t0
            text = csv_path.read_text() if csv_path.exists() else ""
            kernels = parse_ncu_csv(text) or parse_ncu_csv(p.stdout)
            if not kernels:
                raise RuntimeError(f"ncu gave no kernel rows (exit {p.returncode}): "
                                   f"{(p.stderr or text).strip().splitlines()[-3:]}")
            summ = ncu_summary(kernels, self.bw, steps=info["steps"])
            launches = sum(k["launches"] for k in kernels.values())
            summ["ncu_launches_profiled"] = launches
            # the launch count cut the profiled range short: per-step figures cover part of the steps only
            summ["ncu_range_truncated"] = launches >= launch_count
            self.add(dict(name=name, kind=kind, particles=info["particles"],
                          particle_steps_per_s=info.get("particle_steps_per_s"),
                          bytes_per_particle=info.get("bytes_per_particle"), packing=info.get("packing"),
                          profiled_steps=info["steps"], ncu_launch_count=launch_count,
                          copy_bandwidth_bytes_per_s=self.bw,
                          ncu_cache_control="all (caches flushed before each kernel)", ncu_clock_control="none",
                          target_run_s=warm_s, ncu_run_s=ncu_s, **summ))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _sim(scene, device):
    from warp_sphdem.simulation import Simulation

    return Simulation(scene, str(device), log=lambda m: None)


# ---- Nsight Compute CSV -------------------------------------------------------------------------------

_NCU_UNITS = {"byte": 1.0, "kbyte": 1e3, "mbyte": 1e6, "gbyte": 1e9, "nsecond": 1e-9, "usecond": 1e-6,
              "msecond": 1e-3, "second": 1.0}


def parse_ncu_csv(text: str) -> dict:
    """Per-kernel sums from ``ncu --csv`` output: {label: {"launches", "time_s", "dram_read_bytes",
    "dram_write_bytes"}}. Lines before the CSV header (the profiler's own log) are skipped."""
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.startswith('"ID"')), None)
    if start is None:
        return {}
    rows = csv.DictReader(io.StringIO("\n".join(lines[start:])))
    seen: dict = {}
    out: dict = {}
    for r in rows:
        name, metric = r.get("Kernel Name"), r.get("Metric Name")
        if not name or not metric:
            continue
        try:
            val = float(str(r.get("Metric Value", "")).replace(",", ""))
        except ValueError:
            continue
        val *= _NCU_UNITS.get(str(r.get("Metric Unit", "")).strip().lower(), 1.0)
        label = kernel_label(name.split("(")[0].strip())
        k = out.setdefault(label, dict(launches=0, time_s=0.0, dram_read_bytes=0.0, dram_write_bytes=0.0))
        launch = (label, r.get("ID"))
        if launch not in seen:
            seen[launch] = True
            k["launches"] += 1
        if metric.startswith("gpu__time_duration"):
            k["time_s"] += val
        elif metric.startswith("dram__bytes_read"):
            k["dram_read_bytes"] += val
        elif metric.startswith("dram__bytes_write"):
            k["dram_write_bytes"] += val
    return out


def ncu_summary(kernels: dict, copy_bw: float, steps: int = 1, top: int = 16) -> dict:
    """Totals and the top kernels by time, each with its measured DRAM bytes / time as a fraction of the
    copy bandwidth (``roofline_fraction``), per profiled step."""
    tot_t = sum(k["time_s"] for k in kernels.values())
    tot_b = sum(k["dram_read_bytes"] + k["dram_write_bytes"] for k in kernels.values())
    rows = {}
    for label, k in sorted(kernels.items(), key=lambda kv: -kv[1]["time_s"])[:top]:
        b = k["dram_read_bytes"] + k["dram_write_bytes"]
        rows[label] = dict(launches=k["launches"], time_share=k["time_s"] / tot_t if tot_t else None,
                           ms_per_step=1e3 * k["time_s"] / steps, dram_bytes_per_step=b / steps,
                           dram_bytes_per_s=b / k["time_s"] if k["time_s"] else None,
                           roofline_fraction=(b / k["time_s"]) / copy_bw if k["time_s"] else None)
    return dict(ncu_kernel_time_s=tot_t, ncu_dram_bytes=tot_b,
                ncu_roofline_fraction=(tot_b / tot_t) / copy_bw if tot_t else None,
                ncu_kernels=rows)


# ---- profiling target (run under ncu) -----------------------------------------------------------------

def profile_target(kind: str, n: int, steps: int, device: str, cache, settle_time: float = 0.4) -> dict:
    """Builds one benchmark case, warms it up (compile, capture) and times ``steps`` captured steps, then
    runs ``steps`` eager steps between cuProfilerStart and cuProfilerStop (the range ``ncu
    --profile-from-start off`` profiles). Prints one JSON line."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    wp.init()
    dev = wp.get_device(device)
    steps += steps % 2
    if kind == "dem":
        tile = tile_for(n, device, cache, None, settle_time)
        pts, kx, ky = tile_packing(tile, n)
        W = float(tile["width_m"])
        sim = _sim(poured_scene(pts, (kx * W, ky * W), tile["bed_height_m"], True, "ncu-dem"), dev)
        packing = "poured"
    elif kind == "isph":
        sim, packing = _sim(water_block_scene(n), dev), None
    else:
        sc, _ = coupled_scene(n, coupled_tile(n, device, cache, None, settle_time), dev.is_cuda)
        sim, packing = _sim(sc, dev), "poured"
    sim.advance(steps)
    sim.advance(steps)
    _sync(dev)
    t0 = time.perf_counter()
    sim.advance(steps)
    _sync(dev)
    wall = time.perf_counter() - t0
    start = getattr(wp, "cuda_profiler_start", None)
    stop = getattr(wp, "cuda_profiler_stop", None)
    if dev.is_cuda:
        if start is not None:
            start(dev)
        else:
            import ctypes

            with wp.ScopedDevice(dev):
                ctypes.CDLL("libcuda.so.1").cuProfilerStart()
    # eager steps (the solvers' own graphs off too): every kernel a launch of its own for the profiler; a
    # kernel's time and bytes do not depend on whether a graph launched it
    for s in sim.solvers.values():
        if getattr(s, "use_graph", False):
            s.use_graph = False
    for _ in range(steps):
        sim.step()
    _sync(dev)
    if dev.is_cuda:
        if stop is not None:
            stop(dev)
        else:
            import ctypes

            with wp.ScopedDevice(dev):
                ctypes.CDLL("libcuda.so.1").cuProfilerStop()
    np_ = sum(sim.particle_counts().values())
    return dict(kind=kind, particles=int(np_), steps=steps, particle_steps_per_s=np_ * steps / wall,
                bytes_per_particle=sim.device_bytes() / np_, packing=packing)


# ---- command line -------------------------------------------------------------------------------------

def _sizes(text: str) -> list[int]:
    out = []
    for s in text.split(","):
        s = s.strip()
        if not s:
            continue
        v = float(s)
        if not (v >= 100 and v <= 2e9) or v != int(v):
            raise ValueError(s)
        out.append(int(v))
    return out


def add_arguments(p):
    """The options of ``warp-sphdem bench`` (also used by ``tools/bench.py``)."""
    p.add_argument("--only", default=",".join(DEFAULT_GROUPS),
                   help=f"comma-separated groups: {', '.join(GROUPS)} (default {','.join(DEFAULT_GROUPS)})")
    p.add_argument("--sizes", default=None, help="particle counts for dem, isph and coupled, e.g. 1e6,4e6 "
                   "(default 1e6,4e6 on CUDA, 1e4 on the CPU)")
    p.add_argument("--packing", default="poured,lattice", help="DEM packings: poured, lattice")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: first CUDA device, else cpu)")
    p.add_argument("--out", default="bench/results", help="folder of <card>.json (default bench/results)")
    p.add_argument("--seconds", type=float, default=None, help="timed wall seconds per case (default 2 on "
                   "CUDA, 1 on the CPU; at least two guard intervals of steps)")
    p.add_argument("--chunk", type=int, default=None, help="steps per timed chunk (default the scene's "
                   "time.guard_interval, 50)")
    p.add_argument("--main-resolution", default=None, help="preset of the main job (default seed on CUDA, ci on "
                   "the CPU)")
    p.add_argument("--main-end-time", type=float, default=None, help="simulated seconds of the main job (default "
                   "1 on CUDA, 0.05 on the CPU)")
    p.add_argument("--memory-target", type=float, default=1e8, help="particle count the memory group tries")
    p.add_argument("--ncu-size", type=float, default=1e6, help="particles of the ncu runs (default 1e6)")
    p.add_argument("--cache", default=None, help="folder for settled packings reused between runs (default: "
                   "a folder in the system's temporary directory)")
    p.add_argument("--settle-time", type=float, default=0.4, help="pour-and-settle time of the poured tile in s")
    p.add_argument("--fresh", action="store_true", help="drop the rows of earlier runs from the card's file")
    p.add_argument("--quiet", action="store_true")
    return p


def run_bench(args) -> int:
    """``warp-sphdem bench``; bad options raise SceneError (exit 2 from the CLI)."""
    from warp_sphdem.runner import resolve_device
    from warp_sphdem.scene.config import SceneError

    only = [g for g in args.only.split(",") if g]
    bad = [g for g in only if g not in GROUPS]
    if bad or not only:
        raise SceneError(f"--only: {','.join(bad) or args.only!r} is not a group; allowed: {', '.join(GROUPS)}")
    packings = [p for p in args.packing.split(",") if p]
    if not packings or any(p not in ("poured", "lattice") for p in packings):
        raise SceneError(f"--packing: {args.packing!r}; allowed: poured, lattice (comma-separated)")
    sizes = None
    if args.sizes:
        try:
            sizes = _sizes(args.sizes)
        except ValueError as e:
            raise SceneError(f"--sizes: {e} is not a whole particle count; allowed: 100 .. 2e9, comma-separated") \
                from None
    if args.seconds is not None and not (0.0 <= args.seconds <= 3600.0):
        raise SceneError("--seconds: allowed 0 .. 3600 s")
    if args.chunk is not None and not (2 <= args.chunk <= 100_000):
        raise SceneError("--chunk: allowed 2 .. 100000 steps")
    if args.settle_time is not None and not (0.0 < args.settle_time <= 10.0):
        raise SceneError("--settle-time: allowed (0, 10] s")
    device_name = resolve_device(args.device)
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    wp.init()
    device = wp.get_device(device_name)
    gpu = device.is_cuda
    sizes = sizes or ([1_000_000, 4_000_000] if gpu else [10_000])
    seconds = args.seconds if args.seconds is not None else (2.0 if gpu else 1.0)
    cache = Path(args.cache) if args.cache else Path(tempfile.gettempdir()) / "warp-sphdem-bench"
    b = Bench(device, Path(args.out), "warp-sphdem bench " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["bench"]
                                                                       else sys.argv[1:]),
              seconds, cache, args.fresh, args.settle_time, args.quiet)
    b.chunk = args.chunk
    for g in only:
        if g == "dem":
            b.dem(sizes, packings)
        elif g == "isph":
            b.isph(sizes)
        elif g == "coupled":
            b.coupled(sizes)
        elif g == "main":
            b.main_job(args.main_resolution or ("seed" if gpu else "ci"),
                       args.main_end_time if args.main_end_time is not None else (1.0 if gpu else 0.05))
        elif g == "compile":
            b.compile()
        elif g == "memory":
            b.memory(int(args.memory_target))
        elif g == "ncu":
            b.ncu(int(args.ncu_size))
    b.save()
    if not args.quiet:
        print(f"\n{'name':<46} {'particles':>10} {'p-steps/s':>11} {'B/particle':>10} {'wall s/sim s':>12}")
        for r in b.rows:
            pss, bpp, ws = r.get("particle_steps_per_s"), r.get("bytes_per_particle"), r.get("wall_s_per_sim_s")
            print(f"{r['name'][:46]:<46} {r.get('particles') or 0:>10} {(f'{pss:.3e}' if pss else '-'):>11} "
                  f"{(f'{bpp:.0f}' if bpp else '-'):>10} {(f'{ws:.3g}' if ws else '-'):>12}")
        print(f"wrote {b.path}")
    return 0


def _target_main(argv) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="one benchmark case for a profiler (see profile_target)")
    ap.add_argument("--target", required=True, choices=("dem", "isph", "coupled"))
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--settle-time", type=float, default=0.4)
    a = ap.parse_args(argv)
    cache = Path(a.cache) if a.cache else Path(tempfile.gettempdir()) / "warp-sphdem-bench"
    print(json.dumps(profile_target(a.target, a.n, a.steps, a.device, cache, a.settle_time)), flush=True)
    return 0


def merge_results(paths, out) -> dict:
    """One results file from several of the same card: rows by name, a later file's row replacing an
    earlier one's; the header (copy bandwidth, date, command) of the last file."""
    docs = [json.loads(Path(p).read_text()) for p in paths]
    names = {d.get("device_name") for d in docs}
    if len(names) != 1:
        raise ValueError(f"files of different cards: {sorted(map(str, names))}")
    rows: dict = {}
    for d in docs:
        for r in d.get("results", []):
            rows.pop(r["name"], None)
            rows[r["name"]] = r
    doc = {k: v for k, v in docs[-1].items() if k != "results"}
    doc["results"] = list(rows.values())
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def main(argv=None) -> int:
    import argparse

    from warp_sphdem.scene.config import SceneError

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--target" in argv:
        return _target_main(argv)
    if argv[:1] == ["--merge"]:
        ap = argparse.ArgumentParser(prog="python -m warp_sphdem.benchmark --merge",
                                     description="merge results files of one card (later rows win)")
        ap.add_argument("--merge", nargs="+", required=True)
        ap.add_argument("-o", "--output", required=True)
        a = ap.parse_args(argv)
        doc = merge_results(a.merge, a.output)
        print(f"wrote {a.output}: {len(doc['results'])} rows")
        return 0
    ap = add_arguments(argparse.ArgumentParser(prog="warp-sphdem bench", description=__doc__.splitlines()[0]))
    args = ap.parse_args(argv)
    try:
        return run_bench(args)
    except SceneError as e:
        sys.stderr.write(f"warp-sphdem: error: {e}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
