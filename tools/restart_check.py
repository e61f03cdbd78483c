"""Restart agreement on any device: a run to 2T against a run to T resumed to 2T.

    python tools/restart_check.py --device cuda:0 [--scene ground-collapse-dry --resolution ci --T 0.1]

Prints (and writes with --json) the largest position and velocity difference per phase. On the CPU the
two are bitwise identical (tests/test_restart.py); on a GPU, atomics and parallel reductions may sum in
another order, so differences of float32 round-off can appear and grow in a chaotic granular flow.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np


def last_frame(path: Path):
    with h5py.File(path / "frames.h5", "r") as f:
        g = f["frames"][sorted(f["frames"])[-1]]
        return float(g.attrs["time"]), {ph: {k: g[ph][k][()] for k in g[ph]} for ph in g}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--scene", default="ground-collapse-dry", help="built-in scene or .toml (default ground-collapse-dry)")
    ap.add_argument("--resolution", default="ci", help="preset (default ci)")
    ap.add_argument("--T", type=float, default=0.1, help="simulated time of the interrupted run in s; both end at 2T")
    ap.add_argument("--json", default=None, metavar="OUT", help="also write the differences to this JSON file")
    args = ap.parse_args(argv)
    from warp_sphdem.runner import RunOptions, run

    with tempfile.TemporaryDirectory() as tmp:
        a, b = Path(tmp) / "a", Path(tmp) / "b"
        common = dict(scene=args.scene, device=args.device, resolution=args.resolution, quiet=True,
                      overrides=(f"time.checkpoint_interval={args.T}",))
        run(RunOptions(out=str(a), end_time=2 * args.T, **common))
        run(RunOptions(out=str(b), end_time=args.T, **common))
        run(RunOptions(scene=None, device=args.device, resume=str(b), end_time=2 * args.T, quiet=True))
        ta, fa = last_frame(a)
        tb, fb = last_frame(b)
    out = {"device": args.device, "scene": args.scene, "resolution": args.resolution, "T": args.T,
           "time_a": ta, "time_b": tb, "phases": {}}
    for ph in fa:
        live = (fa[ph]["active"] != 0) & (fb[ph]["active"] != 0)
        dx = float(np.abs(fa[ph]["position"][live] - fb[ph]["position"][live]).max()) if live.any() else 0.0
        dv = float(np.abs(fa[ph]["velocity"][live] - fb[ph]["velocity"][live]).max()) if live.any() else 0.0
        out["phases"][ph] = {"max_position_diff_m": dx, "max_velocity_diff_m_s": dv,
                             "retired_differ": int(((fa[ph]["active"] != 0) != (fb[ph]["active"] != 0)).sum())}
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
