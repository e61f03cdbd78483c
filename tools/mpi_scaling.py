"""Strong and weak scaling of ``mpiexec -n N warp-sphdem run`` (a scene across ranks).

Strong scaling runs one scene on 1, 2, 4 ... ranks; weak scaling stretches the scene along x by the rank
count, so that every rank holds the same number of grains. Each run's time is the stepping wall time of its
``summary.json`` (set-up, pre-settle and output excluded), per step. On the CPU every rank is a process
with ``cpu`` as its device; with GPUs each rank takes ``cuda:<local rank>``, so the command runs unchanged
on a several-GPU host. Speed-up = t(1) / t(N); efficiency = speed-up / N (strong) or t(1) / t(N) (weak).

    python tools/mpi_scaling.py --ranks 1,2,4                    # both, ground-collapse-dry at ci
    python tools/mpi_scaling.py --mode strong --scene ground-collapse --end-time 0.1
    python tools/mpi_scaling.py --mode weak --resolution coarse --end-time 0.02 --json scaling.json
    python tools/mpi_scaling.py --ranks 1,2 --resolution coarse --end-time 0.02 --repeat 3 --json docs/mpi_scaling_cpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# ground-collapse-dry at ci, stretched along x by the factor k (the outlet stays shut: open_time 0.3 s)
WEAK_BOX = {"ci": (0.3, 0.05, 0.07, 0.0111), "coarse": (0.3, 0.05, 0.19, 0.00555)}


def weak_overrides(k: int, resolution: str) -> list:
    lx, ly, lz, spacing = WEAK_BOX[resolution]
    region = (f'regions=[{{ phase = "soil", shape = "box", lo = [0.0, 0.0, 0.0], hi = [{lx * k}, {ly}, {lz}], '
              f'spacing = {spacing}, packing = "hcp", jitter = 0.02 }}]')
    return [f"domain.hi=[{lx * k}, {ly}, 0.2]", f"domain.outlet.center=[{0.5 * lx * k}, {0.5 * ly}]", region]


def mpiexec() -> str:
    found = shutil.which("mpiexec", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    if found is None:
        sys.exit("mpi_scaling: mpiexec not found; install the extra: pip install '.[mpi]'")
    return found


def run_once(n: int, args, overrides: list, work: Path) -> dict:
    out = work / f"run-{len(list(work.iterdir()))}"
    cmd = [mpiexec(), "-n", str(n), sys.executable, "-m", "warp_sphdem", "run", args.scene,
           "--resolution", args.resolution, "--end-time", str(args.end_time), "--out", str(out), "--quiet"]
    if args.device:
        cmd += ["--device", args.device]
    for o in list(args.set) + overrides:
        cmd += ["--set", o]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
    if r.returncode != 0:
        sys.exit(f"mpi_scaling: {n} ranks failed (exit {r.returncode}):\n{r.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    shutil.rmtree(out, ignore_errors=True)
    return {"ranks": n, "particles": sum(s["particles"].values()), "steps": s["steps"], "device": s["device"],
            "wall_s": s["wall_time"], "s_per_step": s["wall_time"] / max(1, s["steps"]),
            "held_per_owned": held_per_owned(s["solver_stats"].get("parallel"))}


def held_per_owned(par) -> float:
    """Slots a rank holds over those it owns (1: no ghosts; the soil's in a coupled scene)."""
    if not par:
        return 1.0
    return float((par.get("soil") or par).get("held_per_owned") or 1.0)


def median_run(n: int, args, overrides: list, work: Path) -> dict:
    """The run of median time per step among ``--repeat`` runs (a shared machine's timings scatter)."""
    runs = sorted((run_once(n, args, overrides, work) for _ in range(args.repeat)), key=lambda r: r["s_per_step"])
    row = runs[len(runs) // 2]
    row["repeats_s_per_step"] = [r["s_per_step"] for r in runs]
    return row


def provenance(args) -> dict:
    """What the numbers were measured with: the command, commit, Warp, MPI, cores and date."""
    import datetime
    import platform

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    from mpi4py import MPI
    import warp

    return {"command": "python tools/mpi_scaling.py " + " ".join(sys.argv[1:]), "commit": commit,
            "warp": warp.__version__, "mpi": MPI.Get_library_version().strip().splitlines()[0],
            "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "date": datetime.date.today().isoformat()}


def table(mode: str, rows: list) -> str:
    base = rows[0]["s_per_step"] * rows[0]["ranks"] if mode == "strong" else rows[0]["s_per_step"]
    lines = [f"{mode} scaling ({rows[0]['device']} ranks)",
             f"{'ranks':>5} {'particles':>9} {'steps':>6} {'ms/step':>9} {'speed-up':>8} {'efficiency':>10} "
             f"{'held/owned':>10}"]
    for r in rows:
        if mode == "strong":
            r["speedup"] = base / r["s_per_step"]
            r["efficiency"] = r["speedup"] / r["ranks"]
        else:
            r["speedup"] = r["ranks"] * base / r["s_per_step"]  # particle-steps per s relative to one rank
            r["efficiency"] = base / r["s_per_step"]
        lines.append(f"{r['ranks']:>5} {r['particles']:>9} {r['steps']:>6} {1e3 * r['s_per_step']:>9.3f} "
                     f"{r['speedup']:>8.2f} {r['efficiency']:>10.2f} {r['held_per_owned']:>10.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ranks", default="1,2,4", help="rank counts, comma-separated, starting with the baseline")
    ap.add_argument("--mode", choices=("strong", "weak", "both"), default="both")
    ap.add_argument("--scene", default="ground-collapse-dry", help="scene of the strong runs (DEM soil alone)")
    ap.add_argument("--resolution", default="ci", help=f"preset of the runs (weak scaling: {', '.join(WEAK_BOX)})")
    ap.add_argument("--end-time", type=float, default=0.03, help="simulated time of each run, s")
    ap.add_argument("--device", default=None, help="one device for every rank (default: each rank its own)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="limit of one run, s")
    ap.add_argument("--repeat", type=int, default=1, help="runs per rank count; the median is reported")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args(argv)
    ranks = [int(x) for x in args.ranks.split(",") if x.strip()]
    results = {}
    with tempfile.TemporaryDirectory(prefix="mpi-scaling-") as tmp:
        work = Path(tmp)
        for mode in (("strong", "weak") if args.mode == "both" else (args.mode,)):
            if mode == "weak" and (args.scene != "ground-collapse-dry" or args.resolution not in WEAK_BOX):
                sys.exit(f"mpi_scaling: weak scaling stretches ground-collapse-dry at {' or '.join(WEAK_BOX)}; "
                         f"leave --scene out")
            rows = [median_run(n, args, weak_overrides(n, args.resolution) if mode == "weak" else [], work)
                    for n in ranks]
            print(table(mode, rows), flush=True)
            results[mode] = rows
    if args.json:
        results["provenance"] = provenance(args)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
