"""Dam break (Martin & Moyce 1952) at three resolutions, plus relaxation alpha = 0 vs 0.01.

    python tools/dam_break_convergence.py [--ratios 8 12 16] [--alpha-ratio 8]

Runs scenes/dam-break.toml at a/d = each ratio (slab four particles thick), compares the surge front
with the table (metrics "dam_break") and writes docs/dam_break.json and docs/dam_break.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import warp as wp

from warp_sphdem.metrics_sph import MARTIN_MOYCE_A, DamBreak, load_martin_moyce
from warp_sphdem.scenes import load_scene
from warp_sphdem.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def run(ratio: int, alpha: float = 0.01, end: float = 0.19) -> dict:
    a = MARTIN_MOYCE_A
    d = a / ratio
    t = 4 * d
    over = [f"water.spacing={d}", f"water.relaxation={alpha}", f"time.end={end}",
            f"domain.hi=[{6 * a}, {t}, {3 * a}]",
            f'regions=[{{phase = "water", shape = "box", lo = [0.0, 0.0, 0.0], hi = [{a}, {t}, {2 * a}]}}]']
    sc = load_scene("dam-break", resolution="ci", overrides=over).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    m = DamBreak(sim)
    every = max(1, int(round(sc.time.output_interval / sim.dt)))
    t0 = time.perf_counter()
    m.frame(sim, sim.frame_fields(DamBreak.needs))
    sim.run_until(end, on_frame=lambda s: m.frame(s, s.frame_fields(DamBreak.needs)), frame_every=every)
    r = m.result(sim)
    r.update({"a_over_d": ratio, "relaxation": alpha, "particles": sim.water.count, "dt": sim.dt,
              "wall_time_s": time.perf_counter() - t0})
    return r


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ratios", type=int, nargs=3, default=[8, 12, 16])
    ap.add_argument("--alpha-ratio", type=int, default=8)
    a = ap.parse_args(argv)
    wp.config.quiet = True
    runs = [run(r) for r in a.ratios]
    alpha = [run(a.alpha_ratio, alpha=x) for x in (0.0, 0.01)]
    keys = ("a_over_d", "relaxation", "particles", "front_rms_error", "front_max_error", "volume_drift_rel",
            "density_interior_dev_max", "cg_iterations_mean", "cg_unconverged_steps", "wall_time_s")
    out = {"reference": "Martin & Moyce (1952), ../shared/reference/martin_moyce_1952_dam_break.txt",
           "resolutions": runs, "alpha_study": [{k: r.get(k) for k in keys} for r in alpha]}
    (ROOT / "docs").mkdir(exist_ok=True)
    (ROOT / "docs" / "dam_break.json").write_text(json.dumps(out, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = load_martin_moyce()["front"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952")
    for r in runs:
        f = np.asarray(r["front"])
        ax.plot(f[:, 0], f[:, 1], label=f"ISPH a/d = {r['a_over_d']} (rms {r.get('front_rms_error', float('nan')):.2f})")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x/a")
    ax.legend()
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "dam_break.png", dpi=120)
    for r in runs + alpha:
        print({k: r.get(k) for k in keys})


if __name__ == "__main__":
    main()
