"""One command for every benchmark on the current device: ``python tools/bench.py``.

Writes ``bench/<device>-<date>.json`` with a list ``results`` of objects holding ``name`` (starting
``neighbors``, ``dem``, ``isph``, ``coupled``, ``warp_example_dem``, ``warp_example_sph``), ``device``,
``particles``, ``particle_steps_per_s``, ``bytes_per_particle``, ``roofline_fraction`` (estimated bytes
moved per particle-step x rate / copy bandwidth measured in the same run), and prints a table.

Estimated bytes per particle-step are documented next to each benchmark; they count each kernel's
loads and stores of particle data once (cache reuse of neighbour reads is assumed perfect), so the
roofline fraction is an upper-bound style figure: 1.0 would mean streaming the data at copy speed.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))


def _sync(device):
    wp.synchronize_device(device)


def timed(fn, device, repeat=5, warmup=1):
    for _ in range(warmup):
        fn()
    _sync(device)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        best = min(best, time.perf_counter() - t0)
    return best


def copy_bandwidth(device) -> float:
    """Device copy bandwidth in bytes/s (read + write), from wp.copy of a large float32 array."""
    n = (1 << 26) if wp.get_device(device).is_cuda else (1 << 23)
    a = wp.zeros(n, dtype=float, device=device)
    b = wp.zeros(n, dtype=float, device=device)
    t = timed(lambda: wp.copy(b, a), device, repeat=10)
    return 2.0 * 4.0 * n / t


def lattice_points(n: int, spacing: float, jitter: float = 0.1, seed: int = 0) -> np.ndarray:
    side = int(round(n ** (1.0 / 3.0)))
    nz = int(np.ceil(n / (side * side)))
    ax, ay, az = np.arange(side), np.arange(side), np.arange(nz)
    g = np.stack(np.meshgrid(ax, ay, az, indexing="ij"), -1).reshape(-1, 3)[:n].astype(np.float64)
    rng = np.random.default_rng(seed)
    return ((g + rng.uniform(-jitter, jitter, g.shape)) * spacing).astype(np.float32)


# DEM step (Verlet list): own state ~60 B, ~12 listed pairs with their history read and written in place
# (~300 B), forces and integrator (~100 B); neighbours' data assumed cached: ~450 B per particle-step.
DEM_BYTES = 450.0
# ISPH step: per CG iteration an ELL mat-vec over ~60 stored neighbours (column + value, 8 B each) plus
# ~6 vector streams of 4 B: ~500 B per particle and iteration; plus ~2 kB for predictor, assembly and
# corrector. Multiplied by the measured iterations per step.
ISPH_BYTES_PER_ITER, ISPH_BYTES_FIXED = 500.0, 2000.0


def add_roofline(results, bw):
    for r in results:
        if r.get("roofline_fraction") is not None or not r.get("particle_steps_per_s"):
            continue
        if r["name"].startswith("dem"):
            r["bytes_per_particle_step_est"] = DEM_BYTES
        elif r["name"].startswith("isph"):
            r["bytes_per_particle_step_est"] = ISPH_BYTES_FIXED + ISPH_BYTES_PER_ITER * float(
                r.get("cg_iterations_mean") or 0.0)
        else:
            continue
        r["roofline_fraction"] = r["particle_steps_per_s"] * r["bytes_per_particle_step_est"] / bw
    for r in results:
        if r.get("roofline_bytes_per_s") and r.get("roofline_fraction") is None:
            r["roofline_fraction"] = r["roofline_bytes_per_s"] / bw


# Neighbour search: build (assign 24 B, radix sort ~4 passes x 16 B, ranges 12 B) + count pass
# (x and id of the particle, count out: 20 B) = ~120 B per particle per build+query.
NEIGHBOR_BYTES = 120.0


def bench_neighbors(device, sizes, bw):
    from warp_sphdem.neighbors import NeighborGrid
    from warp_sphdem.kernels import neighbors as nk

    out = []
    d = 0.003
    radius = 2.4 * d  # the SPH support: ~58 neighbours per particle
    for n in sizes:
        x = lattice_points(n, d)
        lo, hi = x.min(0), x.max(0)
        xa = wp.array(x, dtype=wp.vec3, device=device)
        grid = NeighborGrid(lo, hi, radius, n, device=device)
        counts = wp.zeros(n, dtype=wp.int32, device=device)
        ones = wp.ones(n, dtype=wp.int32, device=device)

        def sorted_grid():
            grid.build(xa, ones)
            wp.launch(nk.count_neighbors, dim=n, inputs=[grid.view, xa, ones, radius, counts], device=device)

        t_sorted = timed(sorted_grid, device, repeat=3 if n > 1e6 else 5)
        ref = counts.numpy().copy()

        dims = max(8, min(256, int(round(n ** (1 / 3)))))
        hg = wp.HashGrid(dims, dims, dims, device=device)
        counts_h = wp.zeros(n, dtype=wp.int32, device=device)

        def hash_grid():
            hg.build(xa, radius)
            wp.launch(nk.hashgrid_count_neighbors, dim=n, inputs=[hg.id, xa, radius, counts_h], device=device)

        t_hash = timed(hash_grid, device, repeat=3 if n > 1e6 else 5)
        agree = bool(np.array_equal(ref, counts_h.numpy()))
        for name, t in (("neighbors-sorted-grid", t_sorted), ("neighbors-hashgrid", t_hash)):
            rate = n / t
            out.append(dict(name=f"{name}-{n}", device=str(device), particles=n, time_s=t,
                            particle_steps_per_s=rate, bytes_per_particle=grid.bytes / n if "sorted" in name else None,
                            neighbors_mean=float(ref.mean()), counts_agree=agree,
                            roofline_fraction=rate * NEIGHBOR_BYTES / bw))
        print(f"  neighbors n={n}: sorted {t_sorted * 1e3:.2f} ms, hashgrid {t_hash * 1e3:.2f} ms, agree={agree}",
              flush=True)
    return out


def bench_warp_example_dem(device, frames=10):
    """Warp's own warp.examples.core.example_dem (no contact history, rotation or rolling friction; its
    HashGrid is rebuilt per frame, its 64 sub-steps per frame graph-captured), per particle-step."""
    from warp.examples.core import example_dem

    with wp.ScopedDevice(device):
        ex = example_dem.Example(stage_path=None)
        ex.step()  # compile, capture
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(frames):
            ex.step()
        _sync(device)
        t = time.perf_counter() - t0
    n = len(ex.points)
    steps = frames * ex.sim_substeps
    bytes_per_particle = sum(a.capacity for a in (ex.x, ex.v, ex.f)) / n
    return dict(name=f"warp_example_dem-{n}", device=str(device), particles=n, steps=steps,
                particle_steps_per_s=n * steps / t, sim_seconds_per_wall_second=frames * ex.frame_dt / t,
                bytes_per_particle=bytes_per_particle, roofline_fraction=None)


def _timed_stage(times, name, fn, device):
    _sync(device)
    t0 = time.perf_counter()
    fn()
    _sync(device)
    times[name] = times.get(name, 0.0) + time.perf_counter() - t0


def profile_stages(sim, steps: int) -> dict:
    """Share of wall time per stage of the step, each stage synchronised (an eager, uncaptured pass)."""
    dev = sim.device
    times: dict = {}
    c = sim.solvers.get("coupling")
    water, soil = sim.solvers.get("water"), sim.solvers.get("soil")
    for _ in range(steps):
        if c is not None:
            c.prm.dt = float(sim.dt)
            _timed_stage(times, "coupling_neighbors", c.build_grids, dev)
            _timed_stage(times, "coupling_porosity", c.launch_porosity, dev)
            _timed_stage(times, "coupling_interaction", c.launch_interaction, dev)
        if water is not None:
            if hasattr(water, "stage_neighbors"):
                _timed_stage(times, "sph_neighbors", water.stage_neighbors, dev)
                _timed_stage(times, "sph_predictor", lambda: water.stage_predictor(sim.dt), dev)
                _timed_stage(times, "ppe", lambda: water.stage_ppe(sim.dt), dev)
                _timed_stage(times, "sph_corrector", lambda: water.stage_corrector(sim.dt), dev)
            else:
                _timed_stage(times, "sph", lambda: water.step(sim.dt), dev)
        if soil is not None:
            _timed_stage(times, "dem", lambda: soil.substeps(sim.dt, sim.substeps), dev)
    total = sum(times.values())
    return {k: v / total for k, v in times.items()} if total > 0 else {}


# Coupled step, per SPH step: every grain takes `substeps` DEM steps (DEM_BYTES each), every water particle
# an ISPH step (ISPH_BYTES_* with the measured CG iterations), and both go through the coupling once: two
# grids (~120 B each), porosity (the grain's x, r and the water's x, eps out: ~60 B per pair side, ~20
# grain partners per water particle) and the interaction (drag, buoyancy, reaction: ~300 B per water
# particle, ~100 B per grain). Summed over the phases, per particle-step of the combined count.
COUPLING_BYTES_SOIL, COUPLING_BYTES_WATER = 220.0, 1700.0


def coupled_bytes_per_step(counts: dict, substeps: int, cg_iterations: float) -> float:
    ns, nw = counts.get("soil", 0), counts.get("water", 0)
    return (ns * (substeps * DEM_BYTES + COUPLING_BYTES_SOIL)
            + nw * (ISPH_BYTES_FIXED + ISPH_BYTES_PER_ITER * cg_iterations + COUPLING_BYTES_WATER))


def kernel_profile(sim, steps: int = 2) -> dict:
    """GPU time of each kernel (and memset, memcpy, graph) over ``steps`` eager outer steps, from Warp's
    CUDA activity timing: {name: {"ms_per_step": ..., "calls_per_step": ...}}, largest first. Eager
    launches (the solvers' graphs off meanwhile), so per-node launch gaps of a captured graph are not in
    these times."""
    if not wp.get_device(sim.device).is_cuda:
        return {}
    # the solvers' own step graphs off too, so that their kernels show one by one
    graphs = [(s, s.use_graph) for s in sim.solvers.values() if getattr(s, "use_graph", False)]
    for s, _ in graphs:
        s.use_graph = False
    try:
        wp.synchronize_device(sim.device)
        wp.timing_begin()
        for _ in range(steps):
            sim.step()
        res = wp.timing_end()
    finally:
        for s, flag in graphs:
            s.use_graph = flag
    agg: dict = {}
    for r in res:
        a = agg.setdefault(r.name, [0.0, 0])
        a[0] += r.elapsed
        a[1] += 1
    out = {k: {"ms_per_step": v[0] / steps, "calls_per_step": v[1] / steps}
           for k, v in sorted(agg.items(), key=lambda kv: -kv[1][0])}
    return out


def bench_scene(device, scene: str, resolution: str, sim_time: float, name: str | None = None,
                overrides=(), tweak=None, variant: str | None = None, profile_kernels: bool = False) -> dict:
    """A built-in scene at a preset: simulated seconds per wall second over ``sim_time`` s (graph-captured
    steps, as ``warp-sphdem run`` runs them, frames and outputs aside) and the share of each stage."""
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation

    sc = load_scene(scene, resolution=resolution, gpu=wp.get_device(device).is_cuda, overrides=list(overrides)).scene
    t_build = time.perf_counter()
    sim = Simulation(sc, str(device), log=lambda m: None)
    t_build = time.perf_counter() - t_build
    # a tweak may return a function that undoes what it changed beyond this simulation (module options)
    restore = tweak(sim) if tweak is not None else None
    try:
        return _bench_scene_run(sim, sc, device, scene, resolution, sim_time, name, t_build, variant, profile_kernels)
    finally:
        if callable(restore):
            restore()


def _bench_scene_run(sim, sc, device, scene, resolution, sim_time, name, t_build, variant, profile_kernels):
    chunk = max(2, min(sc.time.guard_interval, int(round(sc.time.output_interval / sim.dt))))
    chunk -= chunk % 2
    sim.advance(chunk)  # compile and capture
    _sync(device)
    n = max(chunk, int(round(sim_time / sim.dt)) // chunk * chunk)
    t0 = time.perf_counter()
    done = 0
    while done < n:
        sim.advance(chunk)
        done += chunk
    _sync(device)
    wall = time.perf_counter() - t0
    trip = sim.check_guard()
    # the state after the timed steps: variants that must not change the result (kernel variants) give the
    # same digest where the run is deterministic
    digest = state_digest(sim)
    water = sim.solvers.get("water")
    cg_it = None
    if water is not None and hasattr(water, "stats"):
        cg_it = water.stats().get("cg_iterations_mean")
    shares = profile_stages(sim, 3)
    kernels = kernel_profile(sim, 2) if profile_kernels else {}
    particles = sum(sim.particle_counts().values())
    bytes_step = coupled_bytes_per_step(sim.particle_counts(), sim.substeps, float(cg_it or 0.0))
    return dict(name=name or f"coupled-{scene}-{resolution}", device=str(device), scene=scene, resolution=resolution,
                particles=particles, particle_counts=sim.particle_counts(), steps=n, dt=sim.dt,
                dem_substeps=sim.substeps, wall_s=wall, sim_time_s=n * sim.dt,
                sim_seconds_per_wall_second=n * sim.dt / wall, particle_steps_per_s=particles * n / wall,
                bytes_per_particle=sim.device_bytes() / max(particles, 1), stage_share=shares,
                build_s=t_build, diverged=trip is not None, cg_iterations_mean=cg_it, variant=variant,
                cg_impl=getattr(water, "cg_impl", None), ppe_preconditioner=getattr(water, "preconditioner", None),
                state_digest=digest,
                bytes_per_particle_step_est=bytes_step / max(particles, 1),
                roofline_bytes_per_s=bytes_step * n / wall, roofline_fraction=None,
                **({"kernel_ms_per_step": kernels} if kernels else {}))


def _full_check_every_step(sim):
    soil = sim.solvers["soil"]
    step = soil.step
    soil.step = lambda dt, full_check=True: step(dt, True)


def _contact_kernel(**changes):
    def tweak(sim):
        from warp_sphdem.kernels.solvers.dem import contact as dc

        soil = sim.solvers["soil"]
        soil.contact_kernel = dc.contact_kernel_variant(soil.contact_kernel, **changes)
    return tweak


def state_digest(sim) -> str:
    """sha1 of every phase's positions: variants that must not change the result compare equal."""
    h = hashlib.sha1()
    for p in sim.phases.values():
        if p.count:
            h.update(p.x.numpy()[: p.count].tobytes())
    return h.hexdigest()


def set_grid_loop_unroll(value: int) -> None:
    """Compile the neighbour-cell sweep modules (kernels.GRID_LOOP_MODULES) with max_unroll ``value`` from
    their next launch on (kernels.GRID_LOOP_MAX_UNROLL is the default; 16 is Warp's)."""
    import importlib

    from warp_sphdem import kernels

    for name in kernels.GRID_LOOP_MODULES:
        m = wp.get_module(importlib.import_module(f"warp_sphdem.kernels.{name}").__name__)
        m.options["max_unroll"] = value
        m.unload()  # rehash and rebuild at the next launch, before a run's graphs are captured


def _grid_loop_unroll(n: int):
    def tweak(sim):
        from warp_sphdem import kernels

        set_grid_loop_unroll(n)
        return lambda: set_grid_loop_unroll(kernels.GRID_LOOP_MAX_UNROLL)
    return tweak


def _dem_block_dim(n: int):
    def tweak(sim):
        sim.solvers["soil"].block_dim = n
    return tweak


def bench_memory(device, kind: str, particles: int, contact_capacity: int | None = None) -> dict:
    """Allocate a ``kind`` scene (dem, isph or coupled) of about ``particles`` and run a few steps: the
    proof that it fits, with the device memory it took."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation

    d = 0.003
    side = (particles * d ** 3) ** (1.0 / 3.0)
    box = [side, side, 1.6 * side]
    regions = []
    if kind in ("dem", "coupled"):
        regions.append({"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [side, side, side if kind == "dem"
                                                                              else 0.5 * side], "spacing": d})
    if kind in ("isph", "coupled"):
        regions.append({"phase": "water", "shape": "box", "lo": [0, 0, 0.5 * side if kind == "coupled" else 0],
                        "hi": [side, side, side], "spacing": d})
    data = {"scene": {"name": f"mem-{kind}"}, "domain": {"lo": [0, 0, 0], "hi": box},
            "modules": {"dem": kind != "isph", "sph": kind != "dem", "coupling": kind == "coupled",
                        "rolling_friction": kind != "isph", "cohesion": kind != "isph"},
            "time": {"end": 1.0, "output_interval": 1.0, "cuda_graph": False}, "regions": regions}
    if contact_capacity:
        data["soil"] = {"contact_capacity": int(contact_capacity)}
    sc = from_dict(Scene, data)
    free0 = wp.get_device(device).free_memory if wp.get_device(device).is_cuda else 0
    sim = Simulation(sc, str(device), log=lambda m: None)
    for _ in range(2):
        sim.step()
    _sync(device)
    free1 = wp.get_device(device).free_memory if wp.get_device(device).is_cuda else 0
    n = sum(sim.particle_counts().values())
    out = dict(name=f"memory-{kind}-{n}", device=str(device), particles=n, particle_counts=sim.particle_counts(),
               device_bytes=sim.device_bytes(), bytes_per_particle=sim.device_bytes() / n,
               allocated_bytes_measured=free0 - free1, particle_steps_per_s=None, roofline_fraction=None)
    del sim
    out["contact_capacity"] = sc.soil.contact_capacity
    return out


def largest_fit(device, kind: str, fill: float = 0.95, tries: int = 4) -> dict | None:
    """The largest ``kind`` scene that fits on the card: the bytes a particle takes at 1e6 particles,
    then ``fill`` of the free memory at that rate, 8 % fewer particles after each failed try."""
    import gc

    small = bench_memory(device, kind, 1_000_000)
    gc.collect()
    wp.synchronize_device(device)
    n = fill * wp.get_device(device).free_memory / small["bytes_per_particle"]
    for _ in range(tries):
        try:
            r = bench_memory(device, kind, int(n))
            r["fill_of_free_memory"] = fill
            return r
        except Exception as e:
            print(f"  memory {kind} at {n:.3e} failed: {str(e).splitlines()[0]}", flush=True)
            del e
            gc.collect()
            wp.synchronize_device(device)
            n *= 0.92
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--only", default="neighbors,dem,isph,coupled,warp_examples")
    ap.add_argument("--sizes", default=None, help="comma-separated particle counts (default by device)")
    ap.add_argument("--out", default=str(ROOT / "bench"))
    ap.add_argument("--tag", default=None, help="file name stem (default <device>-<date>)")
    ap.add_argument("--isph-modes", default="ell", help="PPE operators to time: ell, matrix_free, bsr")
    ap.add_argument("--coupled-variants", default="", help="also time: jacobi (the PPE with Jacobi-CG instead of the multigrid preconditioner), fullcheck (the DEM displacement test as "
                    "its own kernel every step), bd<N> (DEM kernels at N threads per block), warpcg (the PPE "
                    "with warp.optim.linear.cg instead of warp_sphdem.solvers.pcg), cgcg (its Chronopoulos-Gear form), fusedcg / "
                    "persistent (its three-launch / one-launch forms), multigrid (the PPE with the multigrid "
                    "preconditioner whatever the size), contactsolve (the contact kernel with the "
                    "toroid solve compiled in), fastmath (the contact kernel with fast_math), maxreg<N> (the contact "
                    "kernel under a __maxnreg__ cap of N registers, Warp >= 1.20), unroll<N> (the neighbour-cell sweeps "
                    "compiled with max_unroll N; 16 is Warp's default), "
                    "set:<key>=<value> (a scene override, e.g. set:soil.neighbor_skin=0.3)")
    ap.add_argument("--coupled-skip-n20", action="store_true", help="leave out the N = 20 run of the coupled scene")
    ap.add_argument("--isph-tols", default="1e-6", help="CG tolerances to time (1e-6: the validation scenes')")
    ap.add_argument("--isph-cg", default=None, help="CG implementations to time (default auto: what the solver picks by device and size): multigrid (Warp's CG with the "
                    "multigrid V-cycle), hybrid (its hybrid cycle, multigrid.CYCLES), "
                    "fused, persistent, cgcg (warp_sphdem.solvers.pcg's forms), warp (warp.optim.linear.cg); a multigrid name "
                    "+cellgalerkin: level 1's Galerkin product one thread per cell (multigrid.GALERKIN)")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device or ("cuda:0" if wp.get_cuda_device_count() else "cpu"))
    gpu = device.is_cuda
    if args.sizes:
        sizes = [int(float(s)) for s in args.sizes.split(",")]
    else:
        sizes = [10_000, 100_000, 1_000_000, 4_000_000, 16_000_000] if gpu else [10_000, 100_000]
    only = set(args.only.split(","))
    bw = copy_bandwidth(device)
    print(f"device {device} ({device.name}), warp {wp.__version__}, copy bandwidth {bw / 1e9:.1f} GB/s", flush=True)
    results = []
    name = args.tag or f"{'gpu-' + device.name.replace(' ', '_') if gpu else 'cpu'}-{_dt.date.today().isoformat()}"
    path = Path(args.out) / f"{name}.json"

    def save():
        # after every group: a run cut short (a device lease, a timeout) keeps what it measured
        add_roofline(results, bw)
        doc = dict(device=str(device), device_name=device.name, warp_version=wp.__version__,
                   copy_bandwidth_bytes_per_s=bw, date=_dt.datetime.now().isoformat(timespec="seconds"),
                   command=" ".join(sys.argv), results=results)
        Path(args.out).mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=2) + "\n")

    if "neighbors" in only:
        results += bench_neighbors(device, sizes, bw)
    save()
    if "dem" in only:
        try:
            from bench_dem import bench_dem

            results += bench_dem(str(device), sizes, 20 if gpu else 5)
            # cohesion, the one DEM feature the dense block leaves off (liquid bridges at every contact)
            coh = [s for s in sizes if s in (1_000_000, 4_000_000)] if gpu else sizes[:1]
            results += bench_dem(str(device), coh, 20 if gpu else 5, cohesion=True)
        except ImportError as e:
            print(f"  dem benchmark unavailable: {e}")
    save()
    if "warp_examples" in only:
        try:
            results.append(bench_warp_example_dem(device, frames=10 if gpu else 1))
            print(f"  warp example_dem: {results[-1]['particle_steps_per_s']:.3e} particle-steps/s", flush=True)
        except Exception as e:  # the reference must not sink the run
            print(f"  warp example_dem failed: {e}")
        try:
            from bench_isph import bench_warp_example_sph

            results.append(bench_warp_example_sph(str(device)))
        except Exception as e:
            print(f"  warp example_sph unavailable: {e}")
    save()
    if "isph" in only:
        try:
            from bench_isph import bench_isph

            for mode in args.isph_modes.split(","):
                from warp_sphdem.solvers import isph

                cgs = (args.isph_cg or "auto").split(",")
                for tol, impl in ((float(t), c) for t in args.isph_tols.split(",") for c in cgs):
                    results += bench_isph(str(device), [s for s in sizes if s <= (16_000_000 if gpu else 10_000)],
                                          10 if gpu else 3, ppe_mode=mode, tol=tol, cg_impl=impl)
                    for r in results[-1:]:
                        print(f"  {r['name']}: {r['particle_steps_per_s']:.3e} particle-steps/s, "
                              f"{r['cg_iterations_mean']:.0f} CG iterations", flush=True)
        except ImportError as e:
            print(f"  isph benchmark unavailable: {e}")
    save()
    if "coupled" in only:
        try:
            res = "seed" if gpu else "ci"
            # the preset (10 DEM steps per contact time) and the default 20, same run; --coupled-variants
            # adds the step as it was before the fused displacement test and other DEM block sizes
            from warp_sphdem.solvers import isph

            # "<cg_impl>": the PPE solver; "auto": the scene's default (multigrid or Jacobi-CG by size and
            # device, isph.MULTIGRID_MIN_ROWS_*); a CG form's name: that form with the Jacobi preconditioner
            # built in; "multigrid": CG with the multigrid V-cycle
            default_cg = "auto"
            runs = [("", (), None, "preset", default_cg)]
            if not args.coupled_skip_n20:
                runs.append(("-N20", ("time.dem_steps_per_contact=20",), None, "N = 20", default_cg))
            for v in filter(None, args.coupled_variants.split(",")):
                if v == "jacobi":
                    runs.append(("-jacobi", (), None, "PPE solved by Jacobi-CG (fused, 3 launches per iteration; "
                                 "before the multigrid preconditioner)", "fused"))
                elif v == "fullcheck":
                    runs.append(("-fullcheck", (), _full_check_every_step, "displacement test as its own kernel"
                                 " every DEM step (before the fused test)", default_cg))
                elif v == "warpcg":
                    runs.append(("-warpcg", (), None, "PPE solved by warp.optim.linear.cg (before the fused CG)",
                                 "warp"))
                elif v == "cgcg":
                    runs.append(("-cgcg", (), None, "PPE solved by the Chronopoulos-Gear form of warp_sphdem.solvers.pcg "
                                 "(2 launches per iteration)", "cgcg"))
                elif v == "fusedcg":
                    runs.append(("-fusedcg", (), None, "PPE solved by warp_sphdem.solvers.pcg's standard form "
                                 "(3 launches per iteration)", "fused"))
                elif v == "persistent":
                    runs.append(("-persistent", (), None, "PPE solved by warp_sphdem.solvers.pcg's one-launch form "
                                 "(grid barrier)", "persistent"))
                elif v == "multigrid":
                    runs.append(("-multigrid", (), None, "PPE solved by CG with the multigrid V-cycle",
                                 "multigrid"))
                elif v == "contactsolve":
                    runs.append(("-contactsolve", (), _contact_kernel(table_only=False), "contact kernel with the "
                                 "per-call toroid solve compiled in (before the table-only kernel)", default_cg))
                elif v == "fastmath":
                    runs.append(("-fastmath", (), _contact_kernel(fast_math=True), "contact kernel compiled with "
                                 "fast_math", default_cg))
                elif v.startswith("set:"):
                    key = v[4:]
                    name, _, value = key.partition("=")
                    runs.append((f"-{name.split('.')[-1]}{value}", (key,), None, f"override {key}", default_cg))
                elif v.startswith("unroll"):
                    runs.append((f"-{v}", (), _grid_loop_unroll(int(v[6:])), f"neighbour-cell sweeps compiled with "
                                 f"max_unroll {v[6:]} (16: Warp's default, the code before)", default_cg))
                elif v.startswith("maxreg"):
                    from warp_sphdem.kernels.solvers.dem import contact as dem_contact

                    if not dem_contact._HAS_MAXNREG:
                        print(f"  {v}: skipped, Warp {wp.__version__} has no cuda_max_registers (1.20 has)")
                        continue
                    runs.append((f"-{v}", (), _contact_kernel(max_registers=int(v[6:])), f"contact kernel capped at "
                                 f"{v[6:]} registers a thread (__maxnreg__; tools/kernel_resources.py)", default_cg))
                elif v.startswith("bd"):
                    runs.append((f"-{v}", (), _dem_block_dim(int(v[2:])),
                                 f"DEM kernels at {v[2:]} threads per block", default_cg))
                else:
                    raise SystemExit(f"--coupled-variants: unknown variant {v!r} (jacobi, fullcheck, bd<N>, warpcg, cgcg, "
                                     "fusedcg, persistent, multigrid, contactsolve, fastmath, maxreg<N>, unroll<N>, "
                                     "set:<key>=<value>)")

            for tag, ov, tweak, variant, impl in runs:
                saved = isph.CG_IMPL, isph.PRECONDITIONER
                if impl != "auto":
                    isph.CG_IMPL = isph.CG_IMPL if impl == "multigrid" else impl
                    isph.PRECONDITIONER = "multigrid" if impl == "multigrid" else "jacobi"
                try:
                    results.append(bench_scene(device, "ground-collapse", res, 0.2 if gpu else 0.01,
                                               name=f"coupled-ground-collapse-{res}{tag}", overrides=ov,
                                               tweak=tweak, variant=variant, profile_kernels=(tag == "")))
                finally:
                    isph.CG_IMPL, isph.PRECONDITIONER = saved
                r = results[-1]
                print(f"  {r['name']}: {r['sim_seconds_per_wall_second']:.3f} sim s / wall s "
                      f"({1.0 / r['sim_seconds_per_wall_second']:.1f} wall s per sim s), "
                      f"stages {r['stage_share']}", flush=True)
        except Exception as e:
            print(f"  coupled benchmark failed: {e}")
    save()
    if "memory" in only:
        for kind in ("dem", "isph", "coupled") if gpu else ("dem",):
            r = largest_fit(device, kind) if gpu else bench_memory(device, kind, 10_000)
            if r is not None:
                results.append(r)
                print(f"  memory {kind}: {r['particles']} particles, {r['bytes_per_particle']:.0f} B/particle",
                      flush=True)
    save()
    print(f"\n{'name':<34} {'particles':>10} {'p-steps/s':>12} {'B/particle':>11} {'roofline':>9}")
    for r in results:
        bpp = r.get("bytes_per_particle")
        print(f"{r['name']:<34} {r['particles']:>10} {r.get('particle_steps_per_s') or 0:>12.3e} "
              f"{(f'{bpp:.0f}' if bpp else '-'):>11} {r.get('roofline_fraction') or 0:>9.3f}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
