"""Dam break (Martin & Moyce 1952) at three resolutions, plus relaxation alpha = 0 vs 0.01.

    python tools/dam_break_convergence.py [--ratios 8 12 16] [--alpha-ratio 8]
    python tools/dam_break_convergence.py --hydrostatic-alpha   # tank at alpha = 0, 0.01
    python tools/dam_break_convergence.py --set water.gradient_correction=true --tag _corrected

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

from warp_sphdem.metrics.sph import MARTIN_MOYCE_A

from warp_sphdem.metrics.sph import DamBreak

from warp_sphdem.metrics.sph import load_martin_moyce
from warp_sphdem.scene.loading import load_scene
from warp_sphdem.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def run(ratio: int, alpha: float = 0.01, end: float = 0.19, extra=()) -> dict:
    a = MARTIN_MOYCE_A
    d = a / ratio
    t = 4 * d
    over = [f"water.spacing={d}", f"water.relaxation={alpha}", f"time.end={end}",
            f"domain.hi=[{6 * a}, {t}, {3 * a}]",
            f'regions=[{{phase = "water", shape = "box", lo = [0.0, 0.0, 0.0], hi = [{a}, {t}, {2 * a}]}}]', *extra]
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


def hydrostatic(alpha: float) -> dict:
    """The hydrostatic tank (ci preset) with relaxation ``alpha``: metrics "hydrostatic"."""
    from warp_sphdem.metrics.sph import Hydrostatic

    sc = load_scene("hydrostatic", resolution="ci", overrides=[f"water.relaxation={alpha}"]).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    m = Hydrostatic(sim)
    every = max(1, int(round(sc.time.output_interval / sim.dt)))
    m.frame(sim, sim.frame_fields(Hydrostatic.needs))
    sim.run_until(sc.time.end, on_frame=lambda s: m.frame(s, s.frame_fields(Hydrostatic.needs)), frame_every=every)
    m.frame(sim, sim.frame_fields(Hydrostatic.needs))
    r = m.result(sim)
    r.update({"relaxation": alpha, "particles": sim.water.count, "dt": sim.dt, "steps": sim.step_count})
    return r


def self_convergence(runs, t_lo: float = 0.2, t_hi: float = 3.0, n: int = 29) -> dict:
    """RMS difference of the surge-front curves Z(T) of successive resolutions over T in [t_lo, t_hi]:
    shrinking differences show the discretisation converging, independently of the experiment (whose
    early front is affected by the gate release, see Martin & Moyce 1952)."""
    T = np.linspace(t_lo, t_hi, n)
    runs = sorted(runs, key=lambda r: r["a_over_d"])
    z = [np.interp(T, *np.asarray(r["front"]).T) for r in runs]
    pairs = []
    for k in range(len(runs) - 1):
        pairs.append({"a_over_d": [runs[k]["a_over_d"], runs[k + 1]["a_over_d"]],
                      "front_rms_difference": float(np.sqrt(np.mean((z[k + 1] - z[k]) ** 2)))})
    return {"T_range": [t_lo, t_hi], "successive": pairs}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ratios", type=int, nargs=3, default=[8, 12, 16])
    ap.add_argument("--alpha-ratio", type=int, default=8)
    ap.add_argument("--hydrostatic-alpha", action="store_true",
                    help="only the hydrostatic tank at alpha = 0 and 0.01 -> docs/isph_relaxation.json")
    ap.add_argument("--set", nargs="*", default=[], dest="extra", help="extra scene overrides for every run")
    ap.add_argument("--tag", default="", help="suffix of the output names (docs/dam_break<tag>.json/.png)")
    ap.add_argument("--report-only", action="store_true",
                    help="recompute the self-convergence of docs/dam_break<tag>.json without running")
    a = ap.parse_args(argv)
    wp.config.quiet = True
    if a.report_only:
        path = ROOT / "docs" / f"dam_break{a.tag}.json"
        out = json.loads(path.read_text())
        out["self_convergence"] = self_convergence(out["resolutions"])
        path.write_text(json.dumps(out, indent=1))
        print(json.dumps(out["self_convergence"], indent=1))
        return
    if a.hydrostatic_alpha:
        res = [hydrostatic(x) for x in (0.0, 0.01)]
        (ROOT / "docs").mkdir(exist_ok=True)
        (ROOT / "docs" / "isph_relaxation.json").write_text(json.dumps({"hydrostatic_ci": res}, indent=1))
        for r in res:
            print({k: r[k] for k in ("relaxation", "density_interior_dev_max", "volume_drift_rel",
                                     "spurious_velocity_rel", "bottom_pressure_rel_error")})
        return
    ex = tuple(a.extra)
    runs = [run(r, extra=ex) for r in a.ratios]
    base = next((r for r in runs if r["a_over_d"] == a.alpha_ratio), None) or run(a.alpha_ratio, extra=ex)
    alpha = [run(a.alpha_ratio, alpha=0.0, extra=ex), base]
    keys = ("a_over_d", "relaxation", "particles", "front_rms_error", "front_max_error", "volume_drift_rel",
            "density_interior_dev_max", "cg_iterations_mean", "cg_iterations_max", "cg_unconverged_steps",
            "cg_residual_rel_max", "wall_time_s")
    out = {"reference": "Martin & Moyce (1952), ../shared/reference/martin_moyce_1952_dam_break.txt",
           "overrides": list(ex), "resolutions": runs, "alpha_study": [{k: r.get(k) for k in keys} for r in alpha],
           "self_convergence": self_convergence(runs)}
    (ROOT / "docs").mkdir(exist_ok=True)
    (ROOT / "docs" / f"dam_break{a.tag}.json").write_text(json.dumps(out, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = load_martin_moyce()["front"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952")
    for r in runs:
        f = np.asarray(r["front"])
        rms = r.get("front_rms_error", float("nan"))
        ax.plot(f[:, 0], f[:, 1], label=f"ISPH a/d = {r['a_over_d']} (rms {rms:.2f})")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x/a")
    ax.legend()
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / f"dam_break{a.tag}.png", dpi=120)
    for r in runs + alpha:
        print({k: r.get(k) for k in keys})


if __name__ == "__main__":
    main()
