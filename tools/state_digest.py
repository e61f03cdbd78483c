"""Bitwise digests of the full state of the built-in scenes after a fixed number of steps.

    python tools/state_digest.py                      # every built-in scene, ci preset, CPU, 20 steps
    python tools/state_digest.py bounce dam-break --steps 50 --device cpu
    python tools/state_digest.py ground-collapse --steps 200 --set water.supply.level=0.05 \
        --set 'water.supply.walls=["x-","x+"]'           # with scene overrides

For each scene it builds the simulation, advances ``--steps`` outer steps and prints one SHA-256 over
every array a checkpoint holds (the particles of each phase and each solver's state, keyed as in
``checkpoint.h5``), in key order. Two builds of the code that print the same digests advance the same
state bit for bit: the check for a change that must not alter behaviour.
"""

from __future__ import annotations

import argparse
import hashlib
import sys

import numpy as np

from pathlib import Path

# the checkout's own package, whatever else is installed: the digest is of this tree's code
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def digest(name: str, steps: int, device: str, resolution: str = "ci", overrides=()) -> tuple[str, int]:
    import warp as wp

    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation

    loaded = load_scene(name, resolution=resolution, overrides=list(overrides))
    sim = Simulation(loaded.scene, device, log=lambda m: None)
    sim.advance(steps)
    wp.synchronize_device(sim.device)
    h = hashlib.sha256()
    arrays = sim.state_arrays()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key].numpy())
        h.update(key.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest(), sim.step_count


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes", nargs="*", help="built-in scene names (default: all)")
    ap.add_argument("--steps", type=int, default=20, help="outer steps to advance (default 20)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--resolution", default="ci", help="preset (default ci)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from warp_sphdem.scene.loading import builtin_scene_names

    for name in args.scenes or builtin_scene_names():
        d, n = digest(name, args.steps, args.device, args.resolution, args.set)
        print(f"{name:24s} {n:5d} {d}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
