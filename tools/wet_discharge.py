"""Dry versus wet discharge of the ground-collapse box (paper section 5.1, DEM only).

Runs ``ground-collapse-dry``, ``ground-collapse-wet`` at the scene's kappa (7, the paper's section 4.2
calibration repeated with this code), at Table 1's kappa = 15 and at a larger kappa, at one preset (equal
resolution), and writes ``docs/wet_discharge.json`` (discharged mass over time,
flow rates, where the grains move) and ``docs/wet_discharge.png``. The paper: with cohesion the outflow is
much lower and the motion concentrates around the opening; with a larger cohesion the mass stands and
the outflow stops. "Near the outlet" and "moving" are defined by the ``outlet_motion`` metric
(warp_sphdem.metrics.dem): within 2 outlet widths of the opening, faster than 0.1 sqrt(2 g d).
A kappa given here is the scene's ``soil.kappa``: ground-collapse-wet holds it at 3 mm grains
(``soil.kappa_reference_diameter``), so a coarse (6 mm) run uses twice it; each row's ``kappa`` is the factor
used, ``kappa_scene`` the one given. To hold kappa fixed instead, run the scene with
``--set soil.kappa_reference_diameter=0``.

    python tools/wet_discharge.py                       # coarse preset (minutes per run on one CPU core)
    python tools/wet_discharge.py --resolution ci       # quick look
    python tools/wet_discharge.py --large-kappa 60 --end-time 1.0
    python tools/wet_discharge.py --kappas 2,5 --no-dry --out docs/wet_discharge_low_kappa.json
    python tools/wet_discharge.py --openings 0.06,0.09,0.15 --kappas 5,15,30 --end-time 1.3   # opening width study
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

METRICS = '["discharge", "outlet_motion", "cohesion"]'
KEYS = ("discharged_mass_kg", "initial_mass_kg", "remaining_mass_kg", "mean_flow_rate_kg_s", "discharge_stopped_s",
        "moving_near_outlet_pooled", "moving_grains_mean", "sinking_reach_max_m", "moving_speed_threshold_m_s", "near_outlet_distance_m",
        "kappa", "kappa_scene", "water_content", "bond_number", "bridges_mean")


def run_case(label: str, scene: str, resolution: str, kappa: float | None, end_time: float | None,
             device: str = "cpu", keep: str | None = None, water_content: float | None = None,
             opening: float | None = None) -> dict:
    from warp_sphdem.runner import RunOptions, run

    over = [f"scene.metrics={METRICS}"]
    if opening is not None:  # the slot's width along x (m); its extent in y stays the preset's
        from warp_sphdem.scene.loading import load_scene

        depth = load_scene(scene, resolution=resolution, gpu=device != "cpu").scene.domain.outlet.size[1]
        over.append(f"domain.outlet.size=[{opening}, {depth}]")
    if kappa is not None:
        over.append(f"soil.kappa={kappa}")
    if water_content is not None and scene.endswith("-wet"):
        over.append(f"soil.water_content={water_content}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_dir = Path(keep) / label.replace(" ", "_").replace("=", "") if keep else Path(tmp) / "run"
        res = run(RunOptions(scene=scene, device=device, out=str(run_dir), resolution=resolution,
                             overrides=tuple(over), end_time=end_time, quiet=True))
        wall = time.perf_counter() - t0
    s = res.summary
    m = s["metrics"]
    row = {"label": label, "scene": scene, "opening_width_m": opening, "exit_code": res.exit_code, "wall_s": wall,
           "particles": s.get("particles", {}).get("soil") if isinstance(s.get("particles"), dict) else s.get("particles"),
           "discharge": m.get("discharge", []), "moving_fraction_near_outlet": m.get("moving_fraction_near_outlet", []),
           "sinking_reach_m": m.get("sinking_reach_m", [])}
    row.update({k: m.get(k) for k in KEYS})
    return row


def plot(rows: list[dict], path: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for r in rows:
        c = r["discharge"]
        if c:
            ax[0].plot([p[0] for p in c], [p[1] / r["initial_mass_kg"] for p in c], label=r["label"])
        f = [p for p in r["moving_fraction_near_outlet"] if p[1] is not None]
        if f:
            ax[1].plot([p[0] for p in f], [p[1] for p in f], label=r["label"])
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("discharged mass / initial mass")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("moving grains within 2 W of the outlet (fraction)")
    ax[1].set_ylim(0, 1.05)
    for a in ax:
        a.grid(alpha=0.3)
        a.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--large-kappa", type=float, default=100.0)
    ap.add_argument("--kappas", default="",
                    help="instead of the scene's, 15 and --large-kappa: comma-separated kappas")
    ap.add_argument("--no-dry", action="store_true", help="skip the dry run")
    ap.add_argument("--end-time", type=float, default=None, help="simulated end (default: the preset's)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default="docs/wet_discharge.json")
    ap.add_argument("--keep", default=None, help="keep each run's folder (frames.h5, summary.json) under this folder")
    ap.add_argument("--openings", default="",
                    help="comma-separated widths (m) of the floor slot, each case at each (default: the preset's)")
    ap.add_argument("--water-content", type=float, default=None,
                    help="the wet runs' soil.water_content (default: the scene's 0.08)")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    kappas = [float(k) for k in args.kappas.split(",") if k.strip()] or [None, 15.0, args.large_kappa]
    base = [] if args.no_dry else [("dry", "ground-collapse-dry", None)]
    if None in kappas:  # the scene's own kappa, named in the label
        from warp_sphdem.scene.loading import load_scene

        k_scene = load_scene("ground-collapse-wet", resolution=args.resolution, gpu=args.device != "cpu").scene.soil.kappa
    base += [(f"wet kappa={k_scene:g} (scene)" if k is None else f"wet kappa={k:g}", "ground-collapse-wet", k)
             for k in kappas]
    openings = [float(b) for b in args.openings.split(",") if b.strip()] or [None]
    cases = [(lab if b is None else f"{lab} B={b:g}", sc, k, b) for b in openings for lab, sc, k in base]
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"what": "ground-collapse discharge, dry vs wet (paper 5.1), DEM only, same preset",
           "command": "python tools/wet_discharge.py " + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
           "resolution": args.resolution, "device": args.device, "results": rows}
    for label, scene, kappa, opening in cases:
        rows.append(run_case(label, scene, args.resolution, kappa, args.end_time, args.device, args.keep,
                             args.water_content, opening))
        r = rows[-1]
        print(f"{label:>16}: discharged {r['discharged_mass_kg']:.4g} of {r['initial_mass_kg']:.4g} kg, "
              f"mean rate {r['mean_flow_rate_kg_s']}, stopped {r['discharge_stopped_s']}, "
              f"moving near outlet {r['moving_near_outlet_pooled']}, reach {r['sinking_reach_max_m']}, "
              f"wall {r['wall_s']:.0f} s", flush=True)
        out.write_text(json.dumps(doc, indent=1))  # after each case: a run cut short keeps the others
    try:
        plot(rows, out.with_suffix(".png"), f"ground collapse, {args.resolution} preset: dry vs wet")
    except ImportError:  # e.g. a GPU image without matplotlib: plot later from the JSON with plot()
        print("matplotlib missing: no plot")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
