"""Interleaved A/B timing of the neighbour-cell sweeps compiled unrolled (Warp's default max_unroll 16) and
rolled (``kernels.GRID_LOOP_MAX_UNROLL = 1``), in one process, on the current device.

One-off timings on a shared CPU scatter by tens of percent between runs minutes apart, so the two forms
alternate (ABBA order) over ``--rounds`` rounds of ``--steps`` steps each and the minimum of each is
reported, with the state digest of each form (the same operations in the same order: equal digests).

    python tools/unroll_ab.py                          # ground-collapse and dam-break at ci, on the CPU
    python tools/unroll_ab.py --scenes dam-break --device cuda:0 --resolution coarse
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="ground-collapse,dam-break")
    ap.add_argument("--resolution", default="ci")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=40)
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    from bench import set_grid_loop_unroll as set_unroll, state_digest
    from warp_sphdem import kernels
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation

    forms = (16, kernels.GRID_LOOP_MAX_UNROLL)
    for scene in filter(None, args.scenes.split(",")):
        times = {u: [] for u in forms}
        digest = {}
        for rnd in range(args.rounds):
            for u in forms if rnd % 2 == 0 else forms[::-1]:
                set_unroll(u)
                sim = Simulation(load_scene(scene, resolution=args.resolution,
                                            gpu=wp.get_device(args.device).is_cuda).scene,
                                 args.device, log=lambda m: None)
                sim.advance(4)  # compile (and capture on CUDA)
                wp.synchronize_device(args.device)
                t0 = time.perf_counter()
                sim.advance(args.steps)
                wp.synchronize_device(args.device)
                times[u].append(time.perf_counter() - t0)
                digest[u] = state_digest(sim)[:12]
        set_unroll(kernels.GRID_LOOP_MAX_UNROLL)
        for u in forms:
            print(f"{scene} {args.resolution}: max_unroll {u:>2}: {args.steps} steps in "
                  f"{' '.join(f'{t:.3f}' for t in times[u])} s, min {min(times[u]):.3f} s, digest {digest[u]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
