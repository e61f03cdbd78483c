"""The published benchmark set of one card: the ``warp-sphdem bench`` cases that README.md and bench/NOTES.md
quote, each run in its own process under a time limit, its results written to ``OUT/<case>/`` as soon as
it ends, and every finished case merged into ``OUT/<card>.json`` after each one (a suite cut short keeps
what it measured). The last case that fits ``--budget`` starts; the ones after it are listed as skipped.

    python tools/bench_suite.py --out /tmp/suite                        # every case, first CUDA device
    python tools/bench_suite.py --out /tmp/suite --only main,dem-4e6 --budget 540
    python tools/bench_suite.py --list
    python tools/bench_suite.py --out /tmp/suite --device cpu --small   # the same cases at CPU sizes

``--small`` shrinks every size (4e6 to 2e4 and so on, the main job to ``ci``) to try the suite on a laptop.
Copy ``OUT/<card>.json`` to ``bench/results/`` to publish it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# name, time limit (s), ``warp-sphdem bench`` arguments
CASES = [
    ("main", 150, ["--only", "main", "--main-resolution", "seed", "--main-end-time", "1", "--seconds", "2"]),
    ("dem-4e6", 100, ["--only", "dem", "--sizes", "4e6", "--packing", "poured", "--seconds", "2"]),
    # the same grains in the regions' order: what numbering them in cell order gains
    ("dem-4e6-regions", 100, ["--only", "dem", "--sizes", "4e6", "--packing", "poured", "--seconds", "2",
                              "--numbering", "regions"]),
    ("isph-4e6", 80, ["--only", "isph", "--sizes", "4e6", "--seconds", "2"]),
    ("coupled-4e6", 160, ["--only", "coupled", "--sizes", "4e6", "--seconds", "2"]),
    ("ncu", 120, ["--only", "ncu", "--ncu-size", "1e6"]),
    ("scaling", 120, ["--only", "dem,isph,coupled", "--sizes", "1e4,1e5,1e6", "--packing", "poured", "--seconds", "1"]),
    ("scaling-1.6e7", 120, ["--only", "dem,isph,coupled", "--sizes", "1.6e7", "--packing", "poured", "--seconds", "1",
                            "--chunk", "10"]),
    ("memory", 90, ["--only", "memory", "--memory-target", "1e8", "--seconds", "1"]),
    ("scaling-5e7", 150, ["--only", "dem,isph", "--sizes", "5e7", "--packing", "poured", "--seconds", "1",
                          "--chunk", "5"]),
    ("dem-lattice-4e6", 60, ["--only", "dem", "--sizes", "4e6", "--packing", "lattice", "--seconds", "2"]),
]
SMALL = {"4e6": "2e4", "1e4,1e5,1e6": "2e3,5e3,1e4", "1.6e7": "4e4", "5e7": "6e4", "1e6": "1e4", "1e8": "1e5",
         "seed": "ci"}


def small(args: list) -> list:
    """The arguments of a case at CPU sizes."""
    out = [SMALL.get(a, a) for a in args]
    if "--main-end-time" in out:
        out[out.index("--main-end-time") + 1] = "0.05"
    return out


def card_file(folder: Path):
    """The one ``<card>.json`` a case wrote into ``folder`` (None if it wrote none)."""
    found = sorted(folder.glob("*.json"))
    return found[0] if found else None


def merge(out: Path, done: list):
    """Every finished case's results merged into ``OUT/<card>.json`` (later cases' rows win)."""
    files = [f for f in (card_file(out / name) for name in done) if f is not None]
    if not files:
        return None
    target = out / files[0].name
    subprocess.run([sys.executable, "-m", "warp_sphdem.bench", "--merge", *map(str, files), "-o", str(target)],
                   cwd=ROOT, env=_env(), check=True, capture_output=True, text=True)
    return target


def _env() -> dict:
    path = os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return dict(os.environ, PYTHONPATH=path, PYTHONUNBUFFERED="1")


def run_case(name: str, limit: float, bench_args: list, args, out: Path) -> dict:
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "warp_sphdem", "bench", *bench_args, "--settle-time", str(args.settle_time),
           "--fresh", "--out", str(folder)]
    if args.device:
        cmd += ["--device", args.device]
    if args.cache:
        cmd += ["--cache", args.cache]
    t0 = time.perf_counter()
    with open(folder / "log.txt", "w") as log:
        try:
            rc = subprocess.run(cmd, cwd=ROOT, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                                timeout=limit).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    return {"case": name, "exit": rc, "wall_s": round(time.perf_counter() - t0, 1), "limit_s": round(limit, 1),
            "command": "warp-sphdem bench " + " ".join(bench_args)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="folder of the cases' results and the merged <card>.json")
    ap.add_argument("--only", default=None, help="comma-separated case names (default: every case, in order)")
    ap.add_argument("--budget", type=float, default=float("inf"), help="wall seconds for the whole suite")
    ap.add_argument("--device", default=None, help="passed to warp-sphdem bench (default: its own)")
    ap.add_argument("--cache", default=None, help="folder of settled packings (warp-sphdem bench --cache)")
    ap.add_argument("--settle-time", type=float, default=0.6, help="pour-and-settle time of the poured tiles, s")
    ap.add_argument("--small", action="store_true", help="every case at CPU sizes")
    ap.add_argument("--list", action="store_true", help="print the cases and exit")
    args = ap.parse_args(argv)
    cases = [(n, t, small(a) if args.small else a) for n, t, a in CASES]
    if args.only:
        names = [s.strip() for s in args.only.split(",") if s.strip()]
        unknown = sorted(set(names) - {n for n, _, _ in cases})
        if unknown:
            print(f"bench_suite: --only: unknown case {', '.join(unknown)}; allowed: "
                  f"{', '.join(n for n, _, _ in cases)}", file=sys.stderr)
            return 2
        cases = [c for c in cases if c[0] in names]
    if args.list:
        for n, t, a in cases:
            print(f"{n:<16} {t:>4} s  warp-sphdem bench {' '.join(a)}")
        return 0
    if not args.out:
        print("bench_suite: --out: a folder is required", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0, done, report = time.perf_counter(), [], []
    for name, limit, bench_args in cases:
        left = args.budget - (time.perf_counter() - t0)
        if left < 20:
            report.append({"case": name, "exit": "skipped", "wall_s": 0.0, "limit_s": 0.0})
            continue
        row = run_case(name, min(limit, left - 5), bench_args, args, out)
        report.append(row)
        done.append(name)
        target = merge(out, done)
        print(f"{name:<16} exit {row['exit']!s:<8} {row['wall_s']:>6.1f} s   -> {target or 'no results'}", flush=True)
        (out / "suite.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "suite.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0 if all(r["exit"] == 0 for r in report) else 1


if __name__ == "__main__":
    sys.exit(main())
