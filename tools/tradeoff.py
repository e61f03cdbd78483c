"""Speed against accuracy where users make the trade: each knob of a case swept, every setting run with
several fills, errors against a named reference, costs split, the Pareto front computed and one setting
recommended by a written rule.

    python tools/tradeoff.py                          # every case, CPU, ci resolution, 3 fills
    python tools/tradeoff.py --cases dam-break --fills 3 --device cuda:0 --resolution seed
    python tools/tradeoff.py --report-only            # the rule applied again to the stored runs; redraw

Writes ``<out>/tradeoff.json`` (every run), and through ``tools/tradeoff_report.py`` ``tradeoff.md`` (one
table per case and knob) and ``tradeoff.png`` (error against cost on log axes, one panel per case, the
front marked). Results of
earlier runs on other devices or resolutions in the JSON are kept; a run replaces its own entries.

Method (what every figure means):
- fills: each setting runs with ``scene.seed`` = 1 .. F (the random jitter of the packing). The
  spread between the fills of the reference setting (max - min of each measured quantity) is the
  noise floor of that quantity: an error below it is reported as "not resolved", never as a trend.
- errors: each quantity names its reference truthfully. ``published``: Martin & Moyce (1952) for the
  dam-break front (``front_rms_error``). ``analytic``: an exact value, the dam break's volume drift and
  interior density deviation against 0 (incompressible water); reported beside the others, not in the
  rule. ``finest``: the same quantity from the knob's finest setting
  (the smallest step, tightest tolerance, stiffest contacts or finest resolution of the sweep), mean
  over the fills. The error of a setting is the largest, over the case's quantities, of
  |mean(setting) - mean(finest)| relative to the quantity's scale (its mean at the finest setting).
- cost: steady-state wall seconds per simulated second, timed over the steps after the first frame
  (the first frame's steps hold the kernel compilation and graph capture), with set-up
  (scene, placement, pre-settle), compilation and metric evaluation reported apart.
- a setting whose runs had unconverged PPE steps, a near-full neighbour list or a divergence is marked
  and never recommended.
- rule: the recommended setting is the cheapest whose error on every quantity lies within the noise
  floor of the finest setting or within 5 % of the quantity's scale (the same answer where the fills
  coincide, as on a lattice without jitter); if none qualifies, the finest. The Pareto front: the sound
  settings (none of those marks) that no other sound setting beats on both cost and error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REL_FLOOR = 0.05  # where the fills coincide (a lattice without jitter): the error accepted as "same answer"

def _dam_break_resolution(n: int) -> list:
    """The dam-break column of width a = 57.15 mm with n particles across, a slab 4 particles thick (the
    scene's presets are n = 8 and 16)."""
    a, d = 0.05715, 0.05715 / n
    y = 4 * d
    return [f"water.spacing={d:.8g}", f"domain.hi=[0.3429, {y:.8g}, 0.17145]",
            f'regions=[{{phase = "water", shape = "box", lo = [0.0, 0.0, 0.0], hi = [{a}, {y:.8g}, 0.1143]}}]']


# case -> (scene, end time at ci or None for the preset's, quantities, knobs)
# quantity: (name, extractor key, reference kind); knob: (name, [(label, overrides)], index of the finest)
CASES = {
    "dam-break": dict(
        scene="dam-break",
        quantities=[("front_rms_vs_martin_moyce", "front_rms_error", "published"),
                    ("front_at_T2", "front_T2", "finest"), ("front_at_T3", "front_T3", "finest"),
                    # incompressibility, what the PPE tolerance and cap act on directly: against the exact 0
                    ("volume_drift", "volume_drift", "analytic"), ("density_deviation", "density_dev", "analytic")],
        knobs={
            "resolution": ([(f"a/{n}", _dam_break_resolution(n)) for n in (16, 12, 8)], 0),
            "resolution-fine": ([(f"a/{n}", _dam_break_resolution(n)) for n in (32, 24, 16)], 0),
            "cfl": ([(f"cfl={c}", [f"time.cfl={c}"]) for c in (0.05, 0.1, 0.2, 0.4)], 0),
            "ppe_tolerance": ([(f"tol={t:g}", [f"water.ppe_tolerance={t}"]) for t in (1e-8, 1e-6, 1e-4, 1e-2)], 0),
            "ppe_max_iterations": ([(f"cap={c}", [f"water.ppe_max_iterations={c}"]) for c in (500, 50, 10)], 0),
        }),
    "dry-discharge": dict(
        scene="ground-collapse-dry", end=0.8,
        quantities=[("soil_out_0.5s", "soil_0.5", "finest"), ("soil_out_end", "soil_end", "finest")],
        knobs={
            "dem_steps_per_contact": ([(f"N={n}", [f"time.dem_steps_per_contact={n}"]) for n in (40, 20, 10, 5)], 0),
            "stiffness": ([(f"k x{f:g}", [f"soil.stiffness*={f}"]) for f in (4.0, 1.0, 0.25)], 0),
        }),
    "wet-discharge": dict(
        scene="ground-collapse-wet", end=0.8,
        quantities=[("soil_out_0.5s", "soil_0.5", "finest"), ("soil_out_end", "soil_end", "finest")],
        knobs={
            "dem_steps_per_contact": ([(f"N={n}", [f"time.dem_steps_per_contact={n}"]) for n in (40, 20, 10, 5)], 0),
        }),
    "ground-collapse": dict(
        scene="ground-collapse", end=0.5,
        # the presets change grain diameter, water spacing and the fill together (the scene's resolutions)
        quantities=[("soil_out_end", "soil_end", "finest"), ("water_out_end", "water_end", "finest"),
                    ("cavity_width", "cavity_width_max", "finest"), ("roof_height", "roof_end", "finest"),
                    ("surface_settlement", "settlement_end", "finest")],
        knobs={
            "resolution": ([("coarse", ["preset=coarse"]), ("ci", ["preset=ci"])], 0),
            "resolution-fine": ([("fine", ["preset=fine"]), ("seed", ["preset=seed"]), ("coarse", ["preset=coarse"])], 0),
            "dem_steps_per_contact": ([(f"N={n}", [f"time.dem_steps_per_contact={n}"]) for n in (40, 20, 10)], 0),
            "cfl": ([(f"cfl={c}", [f"time.cfl={c}"]) for c in (0.1, 0.2, 0.4)], 0),
            "ppe_tolerance": ([(f"tol={t:g}", [f"water.ppe_tolerance={t}"]) for t in (1e-6, 1e-4, 1e-2)], 0),
            "stiffness": ([(f"k x{f:g}", [f"soil.stiffness*={f}"]) for f in (4.0, 1.0, 0.25)], 0),
        }),
}


def _at(curve, t):
    c = np.asarray(curve, dtype=np.float64).reshape(-1, 2)
    return float(np.interp(t, c[:, 0], c[:, 1])) if len(c) else float("nan")


def quantities(case: str, metrics: dict, t_end: float) -> dict:
    """The measured quantities of one run (SI units: m, kg; the dam-break front in column widths)."""
    q = {}
    if case == "dam-break":
        q["front_rms_error"] = metrics.get("front_rms_error")
        front = metrics.get("front", [])  # [T, Z]: T = t sqrt(2 g / a), Z = front / a
        for T in (2, 3):
            q[f"front_T{T}"] = _at(front, T) if front else float("nan")
        q["volume_drift"] = metrics.get("volume_drift_rel")
        q["density_dev"] = metrics.get("density_interior_dev_max")
        return q
    ds = metrics.get("discharged_soil_kg") or metrics.get("discharge", [])
    q["soil_0.5"] = _at(ds, 0.5)
    q["soil_end"] = _at(ds, t_end)
    q["water_end"] = _at(metrics.get("discharged_water_kg", []), t_end)
    q["cavity_width_max"] = metrics.get("cavity_width_max_m")
    q["roof_end"] = _at(metrics.get("cavity_roof_m", []), t_end)
    q["settlement_end"] = metrics.get("surface_settlement_final_m")
    return q


def _expand(overrides, scene):
    """``key*=f`` scales the scene's value of ``key`` (the stiffness knob: relative to the scene's k_n)."""
    out = []
    for o in overrides:
        if "*=" in o:
            key, f = o.split("*=")
            obj = scene
            for part in key.split("."):
                obj = getattr(obj, part)
            o = f"{key}={float(obj) * float(f):.6g}"
        out.append(o)
    return out


def max_overlap(x: np.ndarray, r: np.ndarray) -> float:
    """Largest overlap of two grains relative to their mean diameter (brute force in chunks; ci sizes)."""
    best = 0.0
    for i in range(0, len(x), 256):
        d = np.linalg.norm(x[i:i + 256, None, :] - x[None, :, :], axis=2)
        ov = (r[i:i + 256, None] + r[None, :]) - d
        idx = np.arange(i, min(i + 256, len(x)))
        ov[np.arange(len(idx)), idx] = -np.inf
        j = np.unravel_index(np.argmax(ov), ov.shape)
        if ov[j] > 0:
            best = max(best, float(ov[j] / (r[idx[j[0]]] + r[j[1]])))
    return best


def run_one(case: str, overrides: list, fill: int, device: str, resolution: str, end: float | None) -> dict:
    """One run in this process: set-up, first frame (compilation, capture), steady steps, metrics."""
    import warp as wp

    from warp_sphdem.metrics.registry import make_metrics
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Diverged, Simulation

    spec = CASES[case]
    for o in overrides:
        if o.startswith("preset="):
            resolution = o.split("=", 1)[1]
    overrides = [o for o in overrides if not o.startswith("preset=")]
    base = load_scene(spec["scene"], resolution=resolution).scene
    ov = _expand(overrides, base) + [f"scene.seed={fill}"]
    t_end = end if end is not None else base.time.end
    loaded = load_scene(spec["scene"], resolution=resolution, overrides=ov, end_time=t_end)
    t0 = time.perf_counter()
    sim = Simulation(loaded.scene, device, log=lambda m: None)
    metrics = make_metrics(sim)
    needs = sorted({n for m in metrics for n in getattr(m, "needs", ())} | {"position"})
    wp.synchronize_device(sim.device)
    setup = time.perf_counter() - t0
    per_frame = max(1, int(round(loaded.scene.time.output_interval / sim.dt)))
    t_metrics = 0.0

    def frame(s):
        nonlocal t_metrics
        tm = time.perf_counter()
        f = s.frame_fields(needs)
        for m in metrics:
            m.frame(s, f)
        t_metrics += time.perf_counter() - tm

    frame(sim)
    status, first, steady, steady_sim = "completed", 0.0, 0.0, 0.0
    try:
        t1 = time.perf_counter()
        sim.run_until(min(t_end, per_frame * sim.dt), on_frame=frame, frame_every=per_frame)
        wp.synchronize_device(sim.device)
        first = time.perf_counter() - t1
        t_start, tm0 = sim.time, t_metrics
        t2 = time.perf_counter()
        sim.run_until(t_end, on_frame=frame, frame_every=per_frame)
        wp.synchronize_device(sim.device)
        steady = time.perf_counter() - t2 - (t_metrics - tm0)
        steady_sim = sim.time - t_start
    except Diverged as e:
        status = "diverged: " + str(e)[:160]
    except Exception as e:  # an overflow is a result of the setting too
        status = "failed: " + str(e).splitlines()[0][:160]
    res = {}
    for m in metrics:
        res.update(m.result(sim))
    stats = sim.stats()
    water = stats.get("water", {})
    soil = stats.get("soil", {})
    flags = []
    if water.get("cg_unconverged_steps"):
        flags.append(f"unconverged PPE in {water['cg_unconverged_steps']} of {water.get('ppe_steps')} steps")
    cap, used = soil.get("contact_capacity"), soil.get("neighbor_list_max")
    if cap and used and used >= 0.9 * cap:
        flags.append(f"contact list {used}/{cap}")
    overlap = None
    if sim.soil is not None and sim.soil.count and len(sim.soil.x.numpy()) <= 20000:
        live = sim.soil.active.numpy()[: sim.soil.count] != 0
        overlap = max_overlap(sim.soil.x.numpy()[: sim.soil.count][live].astype(np.float64),
                              sim.soil.radius.numpy()[: sim.soil.count][live].astype(np.float64))
    return dict(fill=fill, status=status, flags=flags, setup_s=setup, first_frame_s=first,
                steady_wall_s_per_sim_s=(steady / steady_sim) if steady_sim > 0 else None,
                metrics_s=t_metrics, steps=sim.step_count, dt=sim.dt, substeps=sim.substeps,
                particles=sum(sim.particle_counts().values()), overlap_max_rel=overlap,
                quantities=quantities(case, res, t_end))


def summarise(case: str, knob: str, rows: list, finest: int) -> list:
    """Per setting: mean and spread of each quantity over the fills, error against its reference, cost."""
    qspec = CASES[case]["quantities"]
    out = []
    for r in rows:
        fills = [f for f in r["fills"] if f["status"] == "completed"]
        s = dict(label=r["label"], overrides=r["overrides"], fills=len(r["fills"]),
                 completed=len(fills), flags=sorted({x for f in r["fills"] for x in f["flags"]}),
                 status=[f["status"] for f in r["fills"] if f["status"] != "completed"])
        costs = [f["steady_wall_s_per_sim_s"] for f in fills if f["steady_wall_s_per_sim_s"]]
        s["cost_wall_s_per_sim_s"] = float(np.mean(costs)) if costs else None
        s["cost_spread"] = float(np.ptp(costs)) if len(costs) > 1 else 0.0
        for k in ("setup_s", "first_frame_s", "metrics_s"):
            v = [f[k] for f in fills]
            s[k] = float(np.mean(v)) if v else None
        ov = [f["overlap_max_rel"] for f in fills if f.get("overlap_max_rel") is not None]
        s["overlap_max_rel"] = float(max(ov)) if ov else None
        s["q"] = {}
        for name, key, _kind in qspec:
            v = np.array([f["quantities"].get(key) for f in fills], dtype=np.float64)
            v = v[np.isfinite(v)]
            s["q"][name] = dict(mean=float(v.mean()) if len(v) else None,
                                spread=float(np.ptp(v)) if len(v) > 1 else 0.0)
        out.append(s)
    r0 = out[finest]
    for s in out:
        errs, resolved = {}, {}
        for name, _key, kind in qspec:
            m, mf = s["q"][name]["mean"], r0["q"][name]["mean"]
            if m is None or mf is None:
                errs[name] = None
                continue
            if kind in ("published", "analytic"):
                errs[name] = m  # the metric is itself the error against the published data or exact value
                resolved[name] = True
                continue
            scale = abs(mf) if abs(mf) > 0 else 1.0
            e = abs(m - mf) / scale
            floor = max(s["q"][name]["spread"], r0["q"][name]["spread"]) / scale
            errs[name] = e
            resolved[name] = e > floor
            s["q"][name]["noise_floor_rel"] = floor
        s["errors"] = errs
        s["resolved"] = resolved
        fin = [(n, e) for n, e in errs.items() if e is not None and dict((q[0], q[2]) for q in qspec)[n] == "finest"]
        s["error"] = max(e for _, e in fin) if fin else (next(iter(errs.values())) if errs else None)
        s["within_floor"] = all(not resolved.get(n, False) or e <= REL_FLOOR for n, e in fin) if fin else None
    # the front (among the sound settings: an unconverged solve, a near-full list or a divergence is no
    # point of the trade) and the rule
    sound = [not s["flags"] and not s["status"] for s in out]
    pts = [(s["cost_wall_s_per_sim_s"], s["error"]) if ok else (None, None) for s, ok in zip(out, sound)]
    for i, s in enumerate(out):
        c, e = pts[i]
        s["pareto"] = c is not None and e is not None and not any(
            c2 is not None and e2 is not None and c2 <= c and e2 <= e and (c2, e2) != (c, e) for c2, e2 in pts)
    ok = [s for s in out if s["within_floor"] and not s["flags"] and not s["status"] and s["cost_wall_s_per_sim_s"]]
    rec = min(ok, key=lambda s: s["cost_wall_s_per_sim_s"]) if ok else out[finest]
    for s in out:
        s["recommended"] = s is rec
    return out


def _commit() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {', '.join(CASES)}")
    ap.add_argument("--knobs", default=None, help="comma-separated subset of the knobs")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--resolution", default="ci", help="scene preset (ci, coarse, seed)")
    ap.add_argument("--fills", type=int, default=3, help="fills per setting (scene.seed = 1..F), at least 3")
    ap.add_argument("--end", type=float, default=None, help="simulated end time, s (default: the case's)")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--report-only", action="store_true", help="apply the rule to the runs in tradeoff.json and "
                    "rewrite tradeoff.md and .png")
    args = ap.parse_args(argv)
    out = Path(args.out)
    path = out / "tradeoff.json"
    doc = json.loads(path.read_text()) if path.exists() else {}
    if "runs" not in doc:
        doc = {"runs": {}}
    if not args.report_only:
        import datetime as dt

        import warp as wp

        wp.config.quiet = True
        dev = wp.get_device(args.device)
        for case in args.cases.split(","):
            if case not in CASES:
                print(f"--cases: unknown case '{case}'; allowed: {', '.join(CASES)}", file=sys.stderr)
                return 2
            spec = CASES[case]
            for knob, (settings, finest) in spec["knobs"].items():
                if args.knobs and knob not in args.knobs.split(","):
                    continue
                rows = []
                for label, ov in settings:
                    fills = [run_one(case, ov, f, args.device, args.resolution,
                                     args.end if args.end is not None else spec.get("end"))
                             for f in range(1, args.fills + 1)]
                    rows.append(dict(label=label, overrides=ov, fills=fills))
                    c = [f["steady_wall_s_per_sim_s"] for f in fills if f["steady_wall_s_per_sim_s"]]
                    print(f"{case} {knob} {label}: cost {np.mean(c) if c else float('nan'):.3g} wall s/sim s, "
                          f"{[f['status'] for f in fills if f['status'] != 'completed'] or 'completed'}", flush=True)
                key = f"{case}/{knob}/{dev.name}/{args.resolution}"
                doc["runs"][key] = dict(case=case, knob=knob, device=str(dev), device_name=dev.name,
                                        resolution=args.resolution, fills=args.fills, warp_version=wp.__version__,
                                        commit=_commit(), date=dt.date.today().isoformat(),
                                        settings=summarise(case, knob, rows, finest), raw=rows)
                out.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(doc, indent=1) + "\n")
    else:
        # the rule and the references as written now, applied to the stored runs
        for run in doc["runs"].values():
            knob = CASES[run["case"]]["knobs"].get(run["knob"])
            if knob is not None and run.get("raw"):
                run["settings"] = summarise(run["case"], run["knob"], run["raw"], knob[1])
    doc["quantity_names"] = {c: [q[0] for q in spec["quantities"]] for c, spec in CASES.items()}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    from tradeoff_report import write

    write(doc, out, doc["quantity_names"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
