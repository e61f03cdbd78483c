"""The options of ``warp-sphdem bench``, the run of the chosen groups, and ``python -m warp_sphdem.bench``
(the same options, ``--merge A B -o OUT`` to merge results files of one card, ``--target`` for a profiler)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

GROUPS = ("compile", "dem", "isph", "coupled", "main", "memory", "ncu")
DEFAULT_GROUPS = ("dem", "isph", "coupled", "main")


def _sizes(text: str) -> list[int]:
    out = []
    for s in text.split(","):
        s = s.strip()
        if not s:
            continue
        v = float(s)
        if not (v >= 100 and v <= 2e9) or v != int(v):
            raise ValueError(s)
        out.append(int(v))
    return out


def add_arguments(p):
    """The options of ``warp-sphdem bench`` (also those of ``python -m warp_sphdem.bench``)."""
    p.add_argument("--only", default=",".join(DEFAULT_GROUPS),
                   help=f"comma-separated groups: {', '.join(GROUPS)} (default {','.join(DEFAULT_GROUPS)})")
    p.add_argument("--sizes", default=None, help="particle counts for dem, isph and coupled, e.g. 1e6,4e6 "
                   "(default 1e6,4e6 on CUDA, 1e4 on the CPU)")
    p.add_argument("--packing", default="poured,lattice", help="DEM packings: poured, lattice")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: first CUDA device, else cpu)")
    p.add_argument("--out", default="bench/results", help="folder of <card>.json (default bench/results)")
    p.add_argument("--seconds", type=float, default=None, help="timed wall seconds per case (default 2 on "
                   "CUDA, 1 on the CPU; at least two guard intervals of steps)")
    p.add_argument("--chunk", type=int, default=None, help="steps per timed chunk (default the scene's "
                   "time.guard_interval, 50)")
    p.add_argument("--main-resolution", default=None, help="preset of the main job (default seed on CUDA, ci on "
                   "the CPU)")
    p.add_argument("--main-end-time", type=float, default=None, help="simulated seconds of the main job (default "
                   "1 on CUDA, 0.05 on the CPU)")
    p.add_argument("--memory-target", type=float, default=1e8, help="particle count the memory group tries")
    p.add_argument("--ncu-size", type=float, default=1e6, help="particles of the ncu runs (default 1e6)")
    p.add_argument("--cache", default=None, help="folder for settled packings reused between runs (default: "
                   "a folder in the system's temporary directory)")
    p.add_argument("--settle-time", type=float, default=0.4, help="pour-and-settle time of the poured tile in s")
    p.add_argument("--fresh", action="store_true", help="drop the rows of earlier runs from the card's file")
    p.add_argument("--numbering", default="cell", choices=("cell", "regions"),
                   help="scene.numbering of every case (default cell); rows of 'regions' end in -regions")
    p.add_argument("--quiet", action="store_true")
    return p


def check_arguments(args) -> tuple[list, list, list | None]:
    """The groups, packings and sizes (None: the device's default) of ``args``; bad options raise
    SceneError."""
    from warp_sphdem.scene.config import SceneError

    only = [g for g in args.only.split(",") if g]
    bad = [g for g in only if g not in GROUPS]
    if bad or not only:
        raise SceneError(f"--only: {','.join(bad) or args.only!r} is not a group; allowed: {', '.join(GROUPS)}")
    packings = [p for p in args.packing.split(",") if p]
    if not packings or any(p not in ("poured", "lattice") for p in packings):
        raise SceneError(f"--packing: {args.packing!r}; allowed: poured, lattice (comma-separated)")
    sizes = None
    if args.sizes:
        try:
            sizes = _sizes(args.sizes)
        except ValueError as e:
            raise SceneError(f"--sizes: {e} is not a whole particle count; allowed: 100 .. 2e9, comma-separated") \
                from None
    if args.seconds is not None and not (0.0 <= args.seconds <= 3600.0):
        raise SceneError("--seconds: allowed 0 .. 3600 s")
    if args.chunk is not None and not (2 <= args.chunk <= 100_000):
        raise SceneError("--chunk: allowed 2 .. 100000 steps")
    if args.settle_time is not None and not (0.0 < args.settle_time <= 10.0):
        raise SceneError("--settle-time: allowed (0, 10] s")
    return only, packings, sizes


def _run_group(b, g: str, args, sizes, packings):
    from warp_sphdem.bench import mainjob, memory, ncu

    if g == "dem":
        b.dem(sizes, packings)
    elif g == "isph":
        b.isph(sizes)
    elif g == "coupled":
        b.coupled(sizes)
    elif g == "main":
        mainjob.main_job(b, args.main_resolution or ("seed" if b.gpu else "ci"),
                         args.main_end_time if args.main_end_time is not None else (1.0 if b.gpu else 0.05))
    elif g == "compile":
        b.compile()
    elif g == "memory":
        memory.memory(b, int(args.memory_target))
    elif g == "ncu":
        ncu.ncu(b, int(args.ncu_size))


def _print_table(b):
    print(f"\n{'name':<46} {'particles':>10} {'p-steps/s':>11} {'B/particle':>10} {'wall s/sim s':>12}")
    for r in b.rows:
        pss, bpp, ws = r.get("particle_steps_per_s"), r.get("bytes_per_particle"), r.get("wall_s_per_sim_s")
        print(f"{r['name'][:46]:<46} {r.get('particles') or 0:>10} {(f'{pss:.3e}' if pss else '-'):>11} "
              f"{(f'{bpp:.0f}' if bpp else '-'):>10} {(f'{ws:.3g}' if ws else '-'):>12}")
    print(f"wrote {b.path}")


def run_bench(args) -> int:
    """``warp-sphdem bench``; bad options raise SceneError (exit 2 from the CLI)."""
    from warp_sphdem.bench.cases import Bench
    from warp_sphdem.runner import resolve_device

    only, packings, sizes = check_arguments(args)
    device_name = resolve_device(args.device)
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    wp.init()
    device = wp.get_device(device_name)
    gpu = device.is_cuda
    sizes = sizes or ([1_000_000, 4_000_000] if gpu else [10_000])
    seconds = args.seconds if args.seconds is not None else (2.0 if gpu else 1.0)
    cache = Path(args.cache) if args.cache else Path(tempfile.gettempdir()) / "warp-sphdem-bench"
    b = Bench(device, Path(args.out), "warp-sphdem bench " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["bench"]
                                                                       else sys.argv[1:]),
              seconds, cache, args.fresh, args.settle_time, args.quiet)
    b.chunk = args.chunk
    b.numbering = args.numbering
    for g in only:
        _run_group(b, g, args, sizes, packings)
    b.save()
    if not args.quiet:
        _print_table(b)
    return 0


def _merge_main(argv) -> int:
    import argparse

    from warp_sphdem.bench.results import merge_results

    ap = argparse.ArgumentParser(prog="python -m warp_sphdem.bench --merge",
                                 description="merge results files of one card (later rows win)")
    ap.add_argument("--merge", nargs="+", required=True)
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args(argv)
    doc = merge_results(a.merge, a.output)
    print(f"wrote {a.output}: {len(doc['results'])} rows")
    return 0


def main(argv=None) -> int:
    """``python -m warp_sphdem.bench [options]``: the benchmark, a merge (``--merge``) or a profiling target
    (``--target``)."""
    import argparse

    from warp_sphdem.scene.config import SceneError

    argv = list(sys.argv[1:] if argv is None else argv)
    if "--target" in argv:
        from warp_sphdem.bench.ncu import target_main

        return target_main(argv)
    if argv[:1] == ["--merge"]:
        return _merge_main(argv)
    ap = add_arguments(argparse.ArgumentParser(prog="warp-sphdem bench",
                                               description="time the production step on this device; writes "
                                                           "bench/results/<card>.json"))
    args = ap.parse_args(argv)
    try:
        return run_bench(args)
    except SceneError as e:
        sys.stderr.write(f"warp-sphdem: error: {e}\n")
        return 2
