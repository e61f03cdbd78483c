"""Speed against accuracy: sweep resolution, time step, PPE tolerance / iteration cap and DEM sub-steps over
the validation scenes and record, for each setting, the error against the published reference and the
cost (wall time, particle-steps, device memory).

    python tools/tradeoff.py [--device cpu] [--quick] [--out docs]

Writes ``docs/tradeoff.json``, ``docs/tradeoff.md`` (one table per study, recommended settings marked)
and ``docs/tradeoff.png`` (error against wall time, one panel per study, Pareto front drawn), and
rewrites the README's "Speed versus accuracy" section from the results.

Errors (all against published data, never against another run of this code):
- bounce: |e_measured - e_set| / e_set (the restitution law the contact model must reproduce);
- repose-cylinder: |angle - 26.5 deg| / 26.5 deg (the paper's experiment, section 4.1);
- dam-break: RMS of Z = x/a against Martin & Moyce (1952) (``front_rms_error``);
- settling-sphere: |v_t - v_t,ref| / v_t,ref with the drag law solved analytically.
Precision: every kernel is float32; a float64 build is not offered, so the float32/float64 axis is
reported as not supported rather than measured.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# study name -> (scene, resolution, metric extractor, list of (label, overrides), recommended label)
STUDIES = {
    "bounce-dt": ("bounce", "ci", "restitution",
                  [(f"N={n}", [f"time.dem_steps_per_contact={n}"]) for n in (5, 10, 20, 40, 80)], "N=20"),
    "dam-break-resolution": ("dam-break", None, "front",
                             [("ci", []), ("coarse", [])], "coarse"),
    "dam-break-cfl": ("dam-break", "ci", "front",
                      [(f"CFL={c}", [f"time.cfl={c}"]) for c in (0.05, 0.1, 0.2, 0.4)], "CFL=0.2"),
    "dam-break-ppe-tol": ("dam-break", "ci", "front",
                          [(f"tol={t:g}", [f"water.ppe_tolerance={t}"]) for t in (1e-2, 1e-4, 1e-6, 1e-8)],
                          "tol=1e-06"),
    "dam-break-ppe-cap": ("dam-break", "ci", "front",
                          [(f"cap={c}", [f"water.ppe_max_iterations={c}"]) for c in (5, 20, 100, 500)],
                          "cap=500"),
    "repose-dt": ("repose-cylinder", "ci", "repose",
                  [(f"N={n}", [f"time.dem_steps_per_contact={n}"]) for n in (10, 20, 40)], "N=20"),
    "settling-substeps": ("settling-sphere", "ci", "settling",
                          [(f"sub={s}", [f"time.dem_substeps={s}"]) for s in (0, 24, 48, 96)], "sub=0"),
}
QUICK = {"bounce-dt", "dam-break-cfl", "dam-break-ppe-tol", "settling-substeps"}


def error_of(kind: str, metrics: dict):
    if kind == "restitution":
        return abs(metrics["restitution_measured"] - metrics["restitution_set"]) / metrics["restitution_set"]
    if kind == "front":
        return metrics.get("front_rms_error")
    if kind == "repose":
        return abs(metrics["angle_of_repose_deg"] - 26.5) / 26.5
    if kind == "settling":
        return abs(metrics["terminal_velocity"] - metrics["terminal_velocity_reference"]) / \
            metrics["terminal_velocity_reference"]
    raise KeyError(kind)


def run_case(scene, resolution, overrides, device):
    from warp_sphdem.runner import RunOptions, run

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run(RunOptions(scene=scene, device=device, out=str(Path(tmp) / "run"), resolution=resolution or "auto",
                             overrides=tuple(overrides), quiet=True))
        wall = time.perf_counter() - t0
    s = res.summary
    return s, wall


def pareto(points):
    """Indices of the points not dominated in (wall, error), both minimised."""
    keep = []
    for i, (w, e) in enumerate(points):
        if e is None:
            continue
        if not any((w2 <= w and e2 <= e and (w2, e2) != (w, e)) for j, (w2, e2) in enumerate(points)
                   if e2 is not None and j != i):
            keep.append(i)
    return keep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true", help="only the fast studies (CI-sized)")
    ap.add_argument("--studies", default=None, help="comma-separated subset")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--report-only", action="store_true", help="rewrite md, png and README from tradeoff.json")
    args = ap.parse_args(argv)
    if args.report_only:
        out = Path(args.out)
        results = json.loads((out / "tradeoff.json").read_text())
        md = markdown(results)
        (out / "tradeoff.md").write_text(md)
        plot(results, out / "tradeoff.png")
        update_readme(md)
        return 0
    import warp as wp

    wp.config.quiet = True
    from warp_sphdem.scene.loading import builtin_scene_names

    names = builtin_scene_names()
    chosen = args.studies.split(",") if args.studies else [s for s in STUDIES if not args.quick or s in QUICK]
    results = {"device": args.device, "warp_version": wp.__version__, "precision": {
        "float32": "all kernels", "float64": "not supported (kernels are float32 only)"}, "studies": {}}
    for study in chosen:
        scene, resolution, kind, cases, recommended = STUDIES[study]
        if scene not in names:
            print(f"skip {study}: scene {scene} not built in")
            continue
        rows = []
        for label, ov in cases:
            res_name = label if study.endswith("resolution") else resolution
            try:
                s, wall = run_case(scene, res_name, ov, args.device)
            except Exception as e:  # a setting that fails is a result too
                rows.append(dict(label=label, overrides=ov, error=None, failed=str(e).splitlines()[0][:200]))
                print(f"  {study} {label}: failed: {e}")
                continue
            particles = sum(s["particles"].values())
            err = error_of(kind, s["metrics"]) if s.get("status") == "completed" else None
            rows.append(dict(label=label, overrides=ov, resolution=res_name, error=err, wall_time_s=wall,
                             sim_wall_time_s=s["wall_time"], particles=particles, steps=s["steps"],
                             particle_steps=particles * s["steps"], device_bytes=s.get("device_bytes"),
                             status=s.get("status"), recommended=label == recommended))
            print(f"  {study} {label}: error {err}, wall {wall:.1f} s", flush=True)
        front = pareto([(r.get("wall_time_s", math.inf), r.get("error")) for r in rows])
        for i, r in enumerate(rows):
            r["pareto"] = i in front
        results["studies"][study] = dict(scene=scene, error_kind=kind, rows=rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.studies and (out / "tradeoff.json").exists():
        # a partial rerun updates its studies and keeps the others
        old = json.loads((out / "tradeoff.json").read_text())
        if old.get("device") == results["device"]:
            results["studies"] = {**old.get("studies", {}), **results["studies"]}
    (out / "tradeoff.json").write_text(json.dumps(results, indent=2) + "\n")
    md = markdown(results)
    (out / "tradeoff.md").write_text(md)
    plot(results, out / "tradeoff.png")
    update_readme(md)
    print(f"wrote {out / 'tradeoff.json'}, tradeoff.md, tradeoff.png")
    return 0


ERROR_NAMES = {"restitution": "relative error of e", "front": "RMS error of Z (Martin & Moyce)",
               "repose": "relative error vs 26.5 deg", "settling": "relative error of v_t"}


def markdown(results) -> str:
    lines = [f"Measured on `{results['device']}` with Warp {results['warp_version']} by `python tools/tradeoff.py`. "
             "Error is against published data; **bold** rows are the recommended setting, * marks the Pareto "
             "front (no other setting is both faster and more accurate). float64: "
             f"{results['precision']['float64']}.", ""]
    lines += presets_table()
    for study, st in results["studies"].items():
        lines += [f"**{study}** (`{st['scene']}`, {ERROR_NAMES[st['error_kind']]})", "",
                  "| setting | error | wall time [s] | particle-steps | device memory [MiB] |",
                  "| --- | --- | --- | --- | --- |"]
        for r in st["rows"]:
            err = "failed" if r.get("failed") else ("-" if r["error"] is None else f"{r['error']:.3g}")
            mem = r.get("device_bytes")
            cells = [r["label"] + (" *" if r.get("pareto") else ""), err, f"{r.get('wall_time_s', float('nan')):.1f}",
                     f"{r.get('particle_steps', 0):.3g}", f"{mem / 2**20:.2f}" if mem else "-"]
            if r.get("recommended"):
                cells = [f"**{c}**" for c in cells]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


PRESET_OF_RESOLUTION = {8: "dam-break `ci`", 16: "dam-break `coarse`", 20: "dam-break default / `seed`"}


def presets_table() -> list:
    """What the resolution presets cost and what error they give, from tools/dam_break_convergence.py's
    docs/dam_break.json (three resolutions of the same validation case)."""
    path = ROOT / "docs" / "dam_break.json"
    if not path.exists():
        return []
    runs = json.loads(path.read_text()).get("resolutions", [])
    lines = ["**resolution presets** (`dam-break` against Martin & Moyce, from `docs/dam_break.json`, "
             "`python tools/dam_break_convergence.py`)", "",
             "| resolution | preset | particles | front RMS | front max | volume drift | CG iterations | wall time [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in runs:
        a = int(r["a_over_d"])
        lines.append(f"| a/d = {a} | {PRESET_OF_RESOLUTION.get(a, '-')} | {r['particles']} | {r['front_rms_error']:.3f} | "
                     f"{r['front_max_error']:.3f} | {100 * r['volume_drift_rel']:.2f} % | {r['cg_iterations_mean']:.0f} | "
                     f"{r.get('wall_time_s', float('nan')):.0f} |")
    return lines + ["", "Recommended: `coarse` (a/d = 16) where the volume must hold within 1 %; `ci` for smoke tests.", ""]


def plot(results, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no tradeoff.png (pip install warp-sphdem[viz])")
        return
    studies = list(results["studies"].items())
    if not studies:
        return
    cols = min(3, len(studies))
    rows = math.ceil(len(studies) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (name, st) in zip(axes.ravel(), studies):
        pts = [r for r in st["rows"] if r.get("error") is not None]
        ax.set_title(name, fontsize=9)
        if not pts:
            continue
        ax.scatter([r["wall_time_s"] for r in pts], [max(r["error"], 1e-6) for r in pts], c="tab:blue")
        front = sorted((r for r in pts if r.get("pareto")), key=lambda r: r["wall_time_s"])
        ax.plot([r["wall_time_s"] for r in front], [max(r["error"], 1e-6) for r in front], "--", c="tab:gray")
        for r in pts:
            ax.annotate(r["label"], (r["wall_time_s"], max(r["error"], 1e-6)), fontsize=7,
                        color="tab:red" if r.get("recommended") else "k")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel(ERROR_NAMES[st["error_kind"]], fontsize=8)
    for ax in axes.ravel()[len(studies):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def update_readme(md: str):
    readme = ROOT / "README.md"
    text = readme.read_text()
    section = "## Speed versus accuracy\n\n" + md.strip() + "\n\n![error against wall time](docs/tradeoff.png)\n"
    if "## Speed versus accuracy" in text:
        text = re.sub(r"## Speed versus accuracy\n.*?(?=\n## |\Z)", section.rstrip("\n") + "\n", text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    readme.write_text(text)


if __name__ == "__main__":
    sys.exit(main())
