"""Angle of repose versus the rolling-friction coefficient lambda (paper section 4.1, experiment 26.5 deg).

Runs ``repose-cylinder`` at one preset for each lambda and writes ``docs/repose_sweep.json`` plus a table.

    python tools/repose_sweep.py [--resolution ci] [--lambdas 0,0.3,0.6,0.9,1.2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

PAPER_DEG = 26.5


def sweep(resolution: str, lambdas: list[float], device: str = "cpu") -> list[dict]:
    from warp_sphdem.runner import RunOptions, run

    rows = []
    for lam in lambdas:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = run(RunOptions(scene="repose-cylinder", device=device, out=str(Path(tmp) / "run"),
                                 resolution=resolution, overrides=(f"soil.rolling_friction={lam}",), quiet=True))
            m = res.summary["metrics"]
            rows.append({"lambda": lam, "angle_of_repose_deg": m.get("angle_of_repose_deg"),
                         "angle_of_repose_cone_deg": m.get("angle_of_repose_cone_deg"),
                         "heap_height_m": m.get("heap_height_m"), "heap_diameter_m": m.get("heap_diameter_m"),
                         "particles": res.summary["particles"].get("soil"), "status": res.summary["status"],
                         "wall_s": time.perf_counter() - t0})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", default="ci")
    ap.add_argument("--lambdas", default="0,0.3,0.6,0.9,1.2")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "repose_sweep.json"))
    a = ap.parse_args()
    import warp as wp

    wp.config.quiet = True
    rows = sweep(a.resolution, [float(s) for s in a.lambdas.split(",")], a.device)
    Path(a.out).write_text(json.dumps({"scene": "repose-cylinder", "resolution": a.resolution,
                                       "paper_angle_deg": PAPER_DEG, "results": rows}, indent=1))
    print(f"{'lambda':>7} {'fit deg':>8} {'atan(2H/D)':>10} {'H mm':>6} {'D mm':>6} {'vs 26.5':>8}")
    for r in rows:
        ang = r["angle_of_repose_deg"] or 0.0
        print(f"{r['lambda']:7.2f} {ang:8.1f} {r['angle_of_repose_cone_deg'] or 0.0:10.1f} "
              f"{1e3 * (r['heap_height_m'] or 0):6.1f} {1e3 * (r['heap_diameter_m'] or 0):6.1f} {ang - PAPER_DEG:+8.1f}")


if __name__ == "__main__":
    main()
