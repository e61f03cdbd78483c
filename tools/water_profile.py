"""Water-table profile across a box run, from its frames: the water's height (m) in bands of distance
from the x walls (both sides pooled), frame by frame. Shows whether a groundwater supply along the walls
(``water.supply``) raises the table in the bulk or only in its strips.

``python tools/water_profile.py RUN_DIR [--bands 0,0.008,0.02,0.04,0.06,0.09,0.12] [--every 5] [--json OUT]``

A band's height is the 95th percentile of the z of its active water particles (the top of the water
there, as ``metrics_coupled`` reads the far-field table); ``count`` is how many particles it holds.
"""

from __future__ import annotations

import argparse
import json
import sys

import h5py
import numpy as np


def profile(run_dir: str, bands, every: int = 1) -> list[dict]:
    lo, hi = _box_x(run_dir)
    with h5py.File(f"{run_dir}/frames.h5", "r") as f:
        keys = sorted(f["frames"])
        rows = []
        for k in keys[::every]:
            g = f["frames"][k]
            w = g["water"]
            a = w["active"][()] != 0
            x = w["position"][()][a].astype(np.float64)
            dist = np.minimum(x[:, 0] - lo, hi - x[:, 0])
            row = {"time_s": float(g.attrs["time"]), "bands": []}
            for b0, b1 in zip(bands[:-1], bands[1:]):
                sel = (dist >= b0) & (dist < b1)
                row["bands"].append({"from_wall_m": [b0, b1], "height_m": float(np.percentile(x[sel, 2], 95))
                                     if sel.any() else 0.0, "count": int(sel.sum())})
            rows.append(row)
    return rows


def _box_x(run_dir: str) -> tuple[float, float]:
    """The box's x walls (m) from the run's resolved scene."""
    from warp_sphdem.scene.config import load_toml

    dom = load_toml(f"{run_dir}/scene.toml")["domain"]
    return float(dom["lo"][0]), float(dom["hi"][0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--bands", default="0,0.008,0.02,0.04,0.06,0.09,0.12",
                    help="band edges, m from the nearer x wall (increasing)")
    ap.add_argument("--every", type=int, default=1, help="every n-th frame")
    ap.add_argument("--json", help="write the profile here")
    a = ap.parse_args(argv)
    try:
        bands = [float(b) for b in a.bands.split(",")]
    except ValueError:
        print(f"water_profile: --bands: expected comma-separated lengths in m, got {a.bands!r}", file=sys.stderr)
        return 2
    if len(bands) < 2 or any(b1 <= b0 for b0, b1 in zip(bands[:-1], bands[1:])) or bands[0] < 0:
        print("water_profile: --bands: at least two increasing edges >= 0 m", file=sys.stderr)
        return 2
    if a.every < 1:
        print("water_profile: --every: allowed 1 or more", file=sys.stderr)
        return 2
    rows = profile(a.run_dir, bands, a.every)
    for r in rows:
        print(f"{r['time_s']:6.2f} s  " + "  ".join(
            f"{b['from_wall_m'][0] * 1e3:.0f}-{b['from_wall_m'][1] * 1e3:.0f} mm: {b['height_m'] * 1e3:5.1f}"
            for b in r["bands"]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
