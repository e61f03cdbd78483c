"""DEM throughput benchmark: particle-steps per second and device bytes per particle for a dense packing.

Every feature is on: tangential history, rotation, rolling friction, box walls (cohesion optional). The
packing is a jittered cubic lattice at spacing 0.98 d in a closed box (every particle in contact with
its lattice neighbours), settling under gravity while timed.

    python tools/bench_dem.py                 # CPU, small sizes, prints JSON
    python -c "from tools.bench_dem import bench_dem; print(bench_dem('cuda:0', [10**6], 200))"
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
import warp as wp

__all__ = ["bench_dem", "dense_scene"]


def dense_scene(n: int, cohesion: bool = False, *, d: float = 0.003):
    """A scene dict for about ``n`` particles in a cubic box, every DEM feature on."""
    from warp_sphdem.config import from_dict
    from warp_sphdem.schema import Scene

    s = 0.98 * d
    side = max(1, round(n ** (1.0 / 3.0)))
    L = side * s
    data = {
        "scene": {"name": f"bench-dem-{n}", "seed": 1},
        "modules": {"gravity": True, "dem": True, "rolling_friction": True, "cohesion": bool(cohesion)},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [L, L, 1.5 * L], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
        "soil": {"diameter": d, "contact_capacity": 16},
        "time": {"end": 1.0, "output_interval": 1.0},
        "regions": [{"phase": "soil", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [L + 0.49 * s, L + 0.49 * s,
                                                                                  L + 0.49 * s],
                     "spacing": s, "jitter": 0.005}],
    }
    return from_dict(Scene, data, src="bench_dem")


def bench_dem(device: str, sizes: list[int], steps: int, cohesion: bool = False) -> list[dict]:
    from warp_sphdem.simulation import Simulation

    out = []
    for n in sizes:
        sim = Simulation(dense_scene(n, cohesion), device, log=lambda m: None)
        dem = sim.solvers["soil"]
        p = sim.soil
        dt = sim.dt
        for _ in range(3):  # compile and warm up
            dem.step(dt)
        wp.synchronize_device(sim.device)
        t0 = time.perf_counter()
        for _ in range(steps):
            dem.step(dt)
        wp.synchronize_device(sim.device)
        wall = time.perf_counter() - t0
        dem.check()
        dem_bytes = p.bytes() + dem.device_bytes()
        out.append({
            "name": f"dem-cohesion-{p.count}" if cohesion else f"dem-{p.count}",
            "device": str(sim.device),
            "particles": int(p.count),
            "steps": int(steps),
            "wall_s": wall,
            "particle_steps_per_s": p.count * steps / wall,
            "bytes_per_particle": dem_bytes / p.count,
            "contacts_mean": float(dem.contact_counts().mean()),
        })
    return out


if __name__ == "__main__":
    wp.config.quiet = True
    dev = sys.argv[1] if len(sys.argv) > 1 else "cpu"
    res = bench_dem(dev, [1000], 100)
    # 1e4 only if it fits in a minute at the measured rate
    rate = res[0]["particle_steps_per_s"]
    if 10_000 * 100 / rate < 60.0:
        res += bench_dem(dev, [10_000], 100)
    print(json.dumps({"results": res}, indent=1))
