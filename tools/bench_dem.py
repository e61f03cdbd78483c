"""DEM throughput benchmark: particle-steps per second and device bytes per particle for a dense packing.

Every feature is on: tangential history, rotation, rolling friction, box walls (cohesion optional). The
packing is a jittered cubic lattice at spacing 0.98 d in a closed box (every particle in contact with
its lattice neighbours), settling under gravity while timed.

    python tools/bench_dem.py                 # CPU, small sizes, prints JSON
    python tools/bench_dem.py cpu 10000 100   # device, particles, steps
    python tools/bench_dem.py --skin-sweep    # CPU: rebuild frequency and list length against the skin
    python -c "from tools.bench_dem import bench_dem; print(bench_dem('cuda:0', [10**6], 200))"
    python tools/bench_dem.py --boxes cuda:0 seed   # ground-collapse-dry / -wet boxes after the outlet opens
    python tools/bench_dem.py --boxes cpu ci        # the same entries, small (CPU check)

On CUDA the timed steps are captured once as a graph (an even number of steps: the bridge counts are
double buffered) and replayed, as ``Simulation.advance`` runs them; the list rebuild is a conditional
node, so the timing includes the rebuilds the packing needs. ``rebuilds`` counts them where the step runs
uncaptured (CPU, or a CUDA capture failure).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import warp as wp

__all__ = ["bench_dem", "bench_boxes", "dense_scene"]


def dense_scene(n: int, cohesion: bool = False, *, d: float = 0.003, soil: dict | None = None):
    """A scene dict for about ``n`` particles in a cubic box, every DEM feature on."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    s = 0.98 * d
    side = max(1, round(n ** (1.0 / 3.0)))
    L = side * s
    data = {
        "scene": {"name": f"bench-dem-{n}", "seed": 1},
        "modules": {"gravity": True, "dem": True, "rolling_friction": True, "cohesion": bool(cohesion)},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [L, L, 1.5 * L], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
        "soil": {"diameter": d, **(soil or {})},
        "time": {"end": 1.0, "output_interval": 1.0},
        "regions": [{"phase": "soil", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [L + 0.49 * s, L + 0.49 * s,
                                                                                  L + 0.49 * s],
                     "spacing": s, "jitter": 0.005}],
    }
    return from_dict(Scene, data, src="bench_dem")


def bench_dem(device: str, sizes: list[int], steps: int, cohesion: bool = False, *, soil: dict | None = None,
              graph: bool = True, kernel_options: dict | None = None) -> list[dict]:
    """``kernel_options``: contact-kernel variant (keyword arguments of
    ``kernels.dem_contact.contact_forces_kernel``, e.g. ``{"early_gather": True}``); the names get a
    ``+key`` suffix for each option set."""
    from warp_sphdem.kernels.solvers.dem import contact as dc
    from warp_sphdem.simulation import Simulation

    out = []
    for n in sizes:
        sim = Simulation(dense_scene(n, cohesion, soil=soil), device, log=lambda m: None)
        dem = sim.solvers["soil"]
        if kernel_options:
            dem.contact_kernel = dc.contact_kernel_variant(dem.contact_kernel, **kernel_options)
        p = sim.soil
        dt = sim.dt
        for _ in range(4):  # compile and warm up (even: the bridge-count buffers return to the start)
            dem.step(dt)
        wp.synchronize_device(sim.device)
        steps += steps % 2
        cap = None
        if graph and sim.device.is_cuda:
            try:
                with wp.ScopedCapture(device=sim.device) as c:
                    for _ in range(steps):
                        dem.step(dt)
                cap = c.graph
                wp.capture_launch(cap)  # the capture only recorded: run once untimed, as a warm-up
            except Exception as e:  # e.g. a driver without conditional graph nodes: time uncaptured
                print(f"  graph capture failed ({str(e).splitlines()[0]}); timing uncaptured steps", file=sys.stderr)
                cap = None
            wp.synchronize_device(sim.device)
        r0 = dem.rebuilds
        t0 = time.perf_counter()
        if cap is not None:
            wp.capture_launch(cap)
        else:
            for _ in range(steps):
                dem.step(dt)
        wp.synchronize_device(sim.device)
        wall = time.perf_counter() - t0
        dem.check(0)
        dem_bytes = p.bytes() + dem.device_bytes()
        lens = dem.list_lengths()
        out.append({
            "name": (f"dem-cohesion-{p.count}" if cohesion else f"dem-{p.count}")
            + "".join(f"+{k}" for k, v in (kernel_options or {}).items() if v),
            "device": str(sim.device),
            "particles": int(p.count),
            "steps": int(steps),
            "graph": cap is not None,
            "wall_s": wall,
            "particle_steps_per_s": p.count * steps / wall,
            "bytes_per_particle": dem_bytes / p.count,
            "contacts_mean": float(dem.contact_counts().mean()),
            "neighbor_skin": dem.skin / sim.scene.soil.diameter,
            "list_mean": float(lens.mean()),
            "list_max": int(lens.max()),
            "rebuilds": None if cap is not None else int(dem.rebuilds - r0),
        })
    return out


def skin_sweep(n: int = 4000, steps: int = 400, skins=(0.05, 0.1, 0.15, 0.2, 0.3)) -> list[dict]:
    """Rebuilds and list length against the skin for a packing that flows: the dense block of
    :func:`dense_scene` collapsing from a box twice its width after its side walls are removed (the
    grains spread at up to ~sqrt(g h)), the case where rebuilds cost most."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation

    out = []
    for skin in skins:
        for cohesion in (False, True):
            sc = dense_scene(n, cohesion, soil={"neighbor_skin": skin})
            side = sc.domain.hi[0]
            data = {"scene": {"name": "skin-sweep", "seed": 1},
                    "modules": {"gravity": True, "dem": True, "rolling_friction": True, "cohesion": cohesion},
                    "domain": {"lo": [-side, -side, 0.0], "hi": [2 * side, 2 * side, 1.5 * side],
                               "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
                    "soil": {"diameter": sc.soil.diameter, "neighbor_skin": skin},
                    "time": {"end": 1.0, "output_interval": 1.0},
                    "regions": [dict(phase="soil", shape="box", lo=list(sc.regions[0].lo), hi=list(sc.regions[0].hi),
                                     spacing=sc.regions[0].spacing, jitter=sc.regions[0].jitter)]}
            sim = Simulation(from_dict(Scene, data, src="skin_sweep"), "cpu", log=lambda m: None)
            dem = sim.solvers["soil"]
            t0 = time.perf_counter()
            for _ in range(steps):
                dem.step(sim.dt)
            wall = time.perf_counter() - t0
            dem.check(0)
            lens = dem.list_lengths()
            vmax = float(np.linalg.norm(sim.soil.v.numpy(), axis=1).max())
            out.append({"skin": skin, "cohesion": cohesion, "particles": int(sim.soil.count), "steps": steps,
                        "steps_per_rebuild": steps / max(dem.rebuilds, 1), "list_mean": float(lens.mean()),
                        "list_max": int(lens.max()), "contacts_mean": float(dem.contact_counts().mean()),
                        "v_max_end": vmax, "particle_steps_per_s": sim.soil.count * steps / wall})
    return out


def bench_boxes(device: str, resolution: str = "seed", steps: int = 400, *, open_time: float = 0.05,
                settle: float = 0.1) -> list[dict]:
    """``dem-box-dry-<res>`` / ``dem-box-wet-<res>``: the ground-collapse-dry and -wet boxes (same fill), outlet
    opened at ``open_time`` s (the scenes open at 0.3 s; earlier here to keep the untimed settle short), run
    uncaptured to ``settle`` s, then ``steps`` DEM steps timed (graph-captured on CUDA, as ``advance`` runs
    them). Flowing grains: the case where separated bridged pairs are many (bench/NOTES.md, "Cohesion cost")."""
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation

    out = []
    for kind in ("dry", "wet"):
        sc = load_scene(f"ground-collapse-{kind}", resolution=resolution, gpu=wp.get_device(device).is_cuda,
                        overrides=[f"domain.outlet.open_time={open_time}"]).scene
        sim = Simulation(sc, device, log=lambda m: None)
        dem = sim.solvers["soil"]
        p = sim.soil
        n0 = int(round(settle / sim.dt))
        n0 += n0 % 2
        for _ in range(n0):
            sim.step()
        steps += steps % 2
        sim.advance(steps)  # compile and (CUDA) capture, untimed
        wp.synchronize_device(sim.device)
        r0 = dem.rebuilds
        t0 = time.perf_counter()
        sim.advance(steps)
        wp.synchronize_device(sim.device)
        wall = time.perf_counter() - t0
        dem.check(0)
        lens = dem.list_lengths()
        st = dem.stats()
        out.append({
            "name": f"dem-box-{kind}-{resolution}", "device": str(sim.device), "particles": int(p.count),
            "live": int(p.active.numpy()[: p.count].sum()), "steps": int(steps), "dt": sim.dt,
            "t_start_s": (n0 + steps) * sim.dt, "graph": bool(sim.use_graph), "wall_s": wall,
            "particle_steps_per_s": p.count * steps / wall,
            "bytes_per_particle": (p.bytes() + dem.device_bytes()) / p.count,
            "roofline_fraction": None,  # no byte model of the flowing box yet
            "contact_capacity": dem.capacity, "list_mean": float(lens.mean()), "list_max": int(lens.max()),
            "contacts_mean": st.get("contacts_mean"), "bridges_apart": st.get("bridges_apart"),
            "rebuilds": None if sim.use_graph else int(dem.rebuilds - r0),
            "diverged": sim.check_guard() is not None,
        })
    return out


if __name__ == "__main__":
    wp.config.quiet = True
    if "--boxes" in sys.argv:
        rest = [a for a in sys.argv[1:] if a != "--boxes"]
        dev = rest[0] if rest else "cpu"
        res_name = rest[1] if len(rest) > 1 else ("seed" if dev.startswith("cuda") else "ci")
        print(json.dumps({"results": bench_boxes(dev, res_name, 400 if res_name != "ci" else 100)}, indent=1))
        sys.exit(0)
    if "--skin-sweep" in sys.argv:
        print(json.dumps({"skin_sweep": skin_sweep()}, indent=1))
        sys.exit(0)
    dev = sys.argv[1] if len(sys.argv) > 1 else "cpu"
    if len(sys.argv) > 2:
        n, steps = int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 100
        res = bench_dem(dev, [n], steps) + bench_dem(dev, [n], steps, cohesion=True)
        print(json.dumps({"results": res}, indent=1))
        sys.exit(0)
    res = bench_dem(dev, [1000], 100)
    # 1e4 only if it fits in a minute at the measured rate
    rate = res[0]["particle_steps_per_s"]
    if 10_000 * 100 / rate < 60.0:
        res += bench_dem(dev, [10_000], 100)
    print(json.dumps({"results": res}, indent=1))
