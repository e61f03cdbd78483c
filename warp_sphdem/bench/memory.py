"""The ``memory`` group: the largest one-phase scene that fits the device, or the bytes per particle, free
memory and count that show why a target count does not."""

from __future__ import annotations

from warp_sphdem.bench.scenes import make_sim, poured_scene, tile_packing, water_block_scene
from warp_sphdem.bench.timing import sync


def memory(bench, target: int = 100_000_000):
    """The largest DEM (poured) and ISPH scenes that fit: bytes per particle measured at 1e6 (CUDA) or
    1e4 (CPU), then 90 % of the free memory at that rate, or ``target`` if that fits; a few steps timed
    at that size."""
    small = 1_000_000 if bench.gpu else 10_000
    for kind in ("dem", "isph"):
        bench.guarded(f"memory-{kind}", _memory_one, bench, kind, small, target)


def _memory_build(bench, kind, n):
    if kind == "dem":
        tile = bench.poured_tile(n)
        pts, kx, ky = tile_packing(tile, n)
        W = float(tile["width_m"])
        return lambda: make_sim(poured_scene(pts, (kx * W, ky * W), tile["bed_height_m"], True, f"mem-{n}"),
                                bench.device, bench.numbering)
    return lambda: make_sim(water_block_scene(n), bench.device, bench.numbering)


def _memory_one(bench, kind, small, target):
    import gc

    sim = _memory_build(bench, kind, small)()
    n_small = sum(sim.particle_counts().values())
    sim_capacity = int(sim.scene.soil.contact_capacity)
    bpp = sim.device_bytes() / n_small
    sim.advance(2)
    sync(bench.device)
    del sim
    gc.collect()
    sync(bench.device)
    free = bench.device.free_memory if bench.gpu else None
    total = bench.device.total_memory if bench.gpu else None
    fit = int(0.9 * free / bpp) if free else 4 * small
    n_try = min(target, fit)
    if kind == "dem":  # the list's int32 indexing caps a device's grains before its memory does
        from warp_sphdem.solvers.dem import max_grains

        n_try = min(n_try, int(0.98 * max_grains(sim_capacity)))
    note = (f"{target:.0e} particles need {target * bpp / 1e9:.1f} GB at {bpp:.0f} B/particle "
            f"(measured at {n_small}); {free / 1e9:.1f} GB free" if free else "CPU: bytes per particle only")
    bench.say(f"  memory {kind}: {bpp:.0f} B/particle, trying {n_try:.3e} ({note})")
    seconds, bench.seconds = bench.seconds, 0.0
    try:
        row = bench.measure(f"memory-{kind}", _memory_build(bench, kind, n_try), chunk=4)
    finally:
        bench.seconds = seconds
    row.update(kind=kind, target_particles=target, target_fits=bool(free and target * bpp <= 0.9 * free),
               bytes_per_particle_small=bpp, small_particles=n_small, free_bytes_before=free,
               total_bytes=total, note=note, packing="poured" if kind == "dem" else None)
    bench.add(row)
    sync(bench.device)
