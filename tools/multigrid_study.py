"""CG iterations of the PPE with the Jacobi and the multigrid preconditioner on the dam break of
``tools/bench_isph.py`` (tolerance 1e-6, warm-started from the previous step's pressure, as the solver runs):

    python tools/multigrid_study.py [--device cpu] [--sizes 20000,100000,400000] [--steps 3] [--out F.json]

Iteration counts do not depend on the device; the seconds per step printed beside them do (the GPU's
are in ``tools/bench.py --only isph --isph-cg multigrid,fused``).
"""

from __future__ import annotations

import argparse
import json
import time

import warp as wp

from bench_isph import block_scene


def run(device: str, n: int, preconditioner: str, steps: int) -> dict:
    from warp_sphdem.solvers import isph
    from warp_sphdem.simulation import Simulation

    saved, isph.PRECONDITIONER = isph.PRECONDITIONER, preconditioner
    try:
        sim = Simulation(block_scene(n), device, log=lambda m: None)
    finally:
        isph.PRECONDITIONER = saved
    s = sim.solvers["water"]
    sim.step()  # the first step starts CG from P = 0: leave it out
    wp.synchronize_device(device)
    s.reset_stats()
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wp.synchronize_device(device)
    st = s.stats()
    return {"particles": s.n, "preconditioner": s.preconditioner, "steps": steps,
            "cg_iterations_mean": st["cg_iterations_mean"], "cg_iterations_max": st["cg_iterations_max"],
            "cg_unconverged_steps": st["cg_unconverged_steps"], "cg_residual_rel_max": st["cg_residual_rel_max"],
            "seconds_per_step": (time.perf_counter() - t0) / steps, "device": device,
            "levels": s.mg.sizes if s.mg is not None else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="20000,100000,400000")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    wp.config.quiet = True
    rows = []
    for n in (int(v) for v in args.sizes.split(",")):
        for pc in ("jacobi", "multigrid"):
            r = run(args.device, n, pc, args.steps)
            rows.append(r)
            print(f"{r['particles']:>9} {pc:>9}: {r['cg_iterations_mean']:6.1f} CG iterations (max "
                  f"{r['cg_iterations_max']}), {r['seconds_per_step']:.3f} s/step on {args.device}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"command": "python tools/multigrid_study.py " + " ".join(argv or []), "warp": wp.__version__,
                       "results": rows}, f, indent=1)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
