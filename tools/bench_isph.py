"""ISPH benchmark: particle-steps per second of the full step (PPE at the validation tolerance), CG
iterations per step and time share per stage; and Warp's own weakly compressible example_sph.

    python tools/bench_isph.py [--device cpu] [--sizes 2000 8000] [--steps 10] [--ppe-modes ell,matrix_free,bsr]
                               [--tol 1e-6]

prints a JSON list. ``bench_isph(device, sizes, steps)`` and ``bench_warp_example_sph(device, steps)``
are importable.
"""

from __future__ import annotations

import argparse
import json
import time

import warp as wp

__all__ = ["bench_isph", "bench_warp_example_sph", "block_scene"]


def block_scene(n: int, d: float = 0.003, tol: float = 1e-6):
    """A water block of about n particles (square footprint, height 2 x side) in a walled tank with room
    to slosh (tank 2 x the block in x)."""
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    side = max(2, int(round((n / 2.0) ** (1.0 / 3.0))))
    L, H = side * d, 2 * side * d
    data = {
        "scene": {"name": f"isph-{n}"},
        "modules": {"sph": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [2 * L, L, 1.5 * H], "walls": ["x-", "x+", "y-", "y+", "z-"]},
        "water": {"spacing": d, "ppe_tolerance": tol},
        "time": {"end": 1.0, "output_interval": 0.01},
        "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [L, L, H]}],
    }
    return from_dict(Scene, data, src="bench")


def bench_isph(device: str, sizes: list[int], steps: int, ppe_mode: str = "ell", tol: float = 1e-6,
               cg_impl: str = "fused") -> list[dict]:
    """Full ISPH step on :func:`block_scene`; ``ppe_mode`` one of ``warp_sphdem.solvers.isph.PPE_MODES``, ``tol``
    the CG relative tolerance (1e-6: that of the dam-break and hydrostatic validation scenes), ``cg_impl``
    "auto" (the solver's own choice by device and size), "multigrid" (the V-cycle), "hybrid" (the hybrid
    cycle) or one of ``warp_sphdem.solvers.isph.CG_IMPLS`` (with Jacobi); a multigrid name + "+cellgalerkin": level
    1's Galerkin product one thread a cell."""
    from warp_sphdem.solvers import multigrid

    # "<impl>+cellgalerkin": level 1's Galerkin product one thread per cell (multigrid.GALERKIN = "cell")
    cg_impl, plus, variant = cg_impl.partition("+")
    galerkin = "cell" if variant == "cellgalerkin" else multigrid.GALERKIN
    if plus and variant != "cellgalerkin":
        raise ValueError(f"unknown ISPH variant {variant!r}")
    saved_gal, multigrid.GALERKIN = multigrid.GALERKIN, galerkin  # read at every set-up: held for the run
    try:
        return _bench_sizes(device, sizes, steps, ppe_mode, tol, cg_impl, "" if galerkin == "block" else "cellgalerkin-")
    finally:
        multigrid.GALERKIN = saved_gal


def _bench_sizes(device, sizes, steps, ppe_mode, tol, cg_impl, extra_tag) -> list[dict]:
    from warp_sphdem.solvers import isph
    from warp_sphdem.simulation import Simulation

    out = []
    for n in sizes:
        saved, isph.PPE_MODE = isph.PPE_MODE, ppe_mode
        saved_cg, saved_pc, saved_cyc = isph.CG_IMPL, isph.PRECONDITIONER, isph.MULTIGRID_CYCLE
        # "multigrid" / "hybrid": Warp's CG with the multigrid V-cycle / its hybrid form (multigrid.CYCLES);
        # any other name: that CG form with Jacobi
        # "auto": what the solver picks by device and size (isph.MULTIGRID_MIN_ROWS_*, MULTIGRID_CYCLE)
        mg = cg_impl in ("multigrid", "hybrid")
        if cg_impl != "auto":
            isph.PRECONDITIONER = "multigrid" if mg else "jacobi"
            isph.CG_IMPL = "warp" if mg else cg_impl
            isph.MULTIGRID_CYCLE = "hybrid" if cg_impl == "hybrid" else "v"  # "multigrid": the V-cycle
        try:
            sim = Simulation(block_scene(n, tol=tol), device, log=lambda m: None)
        finally:
            isph.PPE_MODE, isph.CG_IMPL, isph.PRECONDITIONER, isph.MULTIGRID_CYCLE = saved, saved_cg, saved_pc, saved_cyc
        s = sim.solvers["water"]
        dt = sim.dt
        sim.step()  # compile and warm up
        wp.synchronize_device(device)
        s.reset_stats()
        share = {"neighbors": 0.0, "predictor": 0.0, "ppe": 0.0, "corrector": 0.0}
        # timed run: the plain step
        t0 = time.perf_counter()
        for _ in range(steps):
            s.step(dt)
        wp.synchronize_device(device)
        wall = time.perf_counter() - t0
        st = s.stats()
        # stage shares from a separately synchronised run (the sync adds nothing to the plain timing above)
        for _ in range(max(1, steps // 2)):
            for name, fn in (("neighbors", s.stage_neighbors), ("predictor", lambda: s.stage_predictor(dt)),
                             ("ppe", lambda: s.stage_ppe(dt)), ("corrector", lambda: s.stage_corrector(dt))):
                wp.synchronize_device(device)
                t = time.perf_counter()
                fn()
                wp.synchronize_device(device)
                share[name] += time.perf_counter() - t
        tot = sum(share.values())
        tag = "" if ppe_mode == "ell" else f"{ppe_mode.replace('_', '-')}-"
        tag += "" if tol == 1e-6 else f"tol{tol:g}-"
        if s.preconditioner == "multigrid":
            tag += "multigrid-" if s.mg.cycle == "v" else f"multigrid-{s.mg.cycle}-"
            tag += extra_tag
        else:
            tag += {"fused": "", "warp": "warpcg-"}.get(s.cg_impl, f"{s.cg_impl}-") if ppe_mode == "ell" else ""
        out.append({
            "name": f"isph-{tag}{n}",
            "device": str(device),
            "particles": s.n,
            "wall_particles": s.n_wall,
            "steps": steps,
            "dt": dt,
            "particle_steps_per_s": s.n * steps / wall,
            "sim_seconds_per_wall_second": dt * steps / wall,
            "bytes_per_particle": (sim.device_bytes()) / max(s.n, 1),
            "cg_iterations_mean": st["cg_iterations_mean"],
            "cg_iterations_max": st["cg_iterations_max"],
            "cg_tolerance": tol,
            "ppe_seconds_per_cg_iteration": (share["ppe"] / max(1, steps // 2)) / max(st["cg_iterations_mean"], 1.0),
            "cg_unconverged_steps": st["cg_unconverged_steps"],
            "ppe_mode": s.ppe_mode,
            "cg_impl": s.cg_impl,
            "ppe_preconditioner": s.preconditioner,
            "multigrid_levels": s.mg.sizes if s.mg is not None else None,
            "multigrid_cycle": s.mg.cycle if s.mg is not None else None,
            "stage_time_share": {k: v / tot for k, v in share.items()},
        })
        if wp.get_device(device).is_cuda and n >= 1_000_000:
            # per-kernel GPU time: which of the non-PPE kernels carry the ~20 % of the step outside the solve
            from bench import kernel_profile

            out[-1]["kernel_ms_per_step"] = dict(list(kernel_profile(sim, 2).items())[:24])
    return out


def bench_warp_example_sph(device: str, steps: int = 2) -> dict:
    """Warp's warp.examples.core.example_sph (weakly compressible, its default 0.8 smoothing length):
    ``steps`` calls of Example.step(), each ``sim_step_to_frame_ratio`` sub-steps of ``Example.dt``."""
    from warp.examples.core.example_sph import Example

    with wp.ScopedDevice(device):
        ex = Example(stage_path=None)
        ex.step()  # compile
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            ex.step()
        wp.synchronize_device(device)
        wall = time.perf_counter() - t0
    sub = steps * ex.sim_step_to_frame_ratio
    return {
        "name": "warp_example_sph",
        "device": str(device),
        "particles": ex.n,
        "steps": sub,
        "dt": ex.dt,
        "particle_steps_per_s": ex.n * sub / wall,
        "sim_seconds_per_wall_second": ex.dt * sub / wall,
        "note": "weakly compressible, model units (dt in its own time unit, not SI)",
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--example-steps", type=int, default=1)
    ap.add_argument("--no-example", action="store_true")
    ap.add_argument("--ppe-modes", default="ell", help="comma-separated: ell, matrix_free, bsr")
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--cg", default="fused", help="comma-separated CG implementations: fused, warp")
    a = ap.parse_args(argv)
    wp.config.quiet = True
    res = []
    for mode in a.ppe_modes.split(","):
        for impl in a.cg.split(","):
            res += bench_isph(a.device, a.sizes, a.steps, ppe_mode=mode, tol=a.tol, cg_impl=impl)
    if not a.no_example:
        res.append(bench_warp_example_sph(a.device, a.example_steps))
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
