"""Command line: ``warp-sphdem run | list | export-usd | render | bench``.

Exit codes: 0 done, 1 internal error, 2 bad input (one-line message, nothing written), 3 diverged.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "EXIT_OK", "EXIT_INTERNAL", "EXIT_BAD_INPUT", "EXIT_DIVERGED"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_DIVERGED = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        sys.stderr.write(f"warp-sphdem: error: {message}\n")
        sys.exit(EXIT_BAD_INPUT)


def _positive_time(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--end-time: '{text}' is not a number; allowed: a time >= 0 s") from None
    if not (v >= 0.0) or v == float("inf"):
        raise argparse.ArgumentTypeError(f"--end-time: {text} is out of range; allowed: a finite time >= 0 s")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="warp-sphdem", description="ISPH-DEM simulator of soil-water disasters (NVIDIA Warp)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run a scene (built-in name or a .toml path)")
    r.add_argument("scene", nargs="?", help="built-in scene name or path to a scene .toml")
    r.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: first CUDA device, else cpu)")
    r.add_argument("--out", default=None, help="output folder (default runs/<scene>-<time>)")
    r.add_argument("--end-time", type=_positive_time, default=None, help="simulated end time in s")
    r.add_argument("--resolution", default="auto", help="preset: auto (default), ci, coarse, seed, ...")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. --set soil.friction=0.4 (repeatable)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument("--usd", action="store_true", help="also write scene.usdc frame by frame")
    r.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")

    sub.add_parser("list", help="list the built-in scenes")

    e = sub.add_parser("export-usd", help="write a USD stage from a run's frames.h5")
    e.add_argument("run_dir")
    e.add_argument("--stride", type=int, default=1)
    e.add_argument("--fields", default=None, help="comma-separated primvars (default: all present)")
    e.add_argument("--ascii", action="store_true", help="write .usda instead of .usdc")
    e.add_argument("--color-by", default="vz", help="field for displayColor")

    rd = sub.add_parser("render", help="PNG cross-sections of a run")
    rd.add_argument("run_dir")
    rd.add_argument("--field", default="vz")
    rd.add_argument("--slice", default=None, help="e.g. y=0.025 (a slab of one particle diameter)")
    rd.add_argument("--frames", default=None, help="e.g. 0,5,10 or 0:20:5 (default: 6 evenly spaced)")

    from warp_sphdem.bench.cli import add_arguments as _bench_arguments

    _bench_arguments(sub.add_parser("bench", help="time the step on this device; writes bench/results/<card>.json"))
    v = sub.add_parser("validate", help="run validation cases against their references (validation/)")
    v.add_argument("cases", nargs="*", metavar="CASE", help="case names (default: all)")
    v.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: first CUDA device, else cpu)")
    v.add_argument("--resolution", default=None,
                   help="ci, coarse or seed for every case (default: each case's own, ci-sized on the CPU)")
    v.add_argument("--out", default=None, help="results file (default validation/results-<device>.json here)")
    return p


def _cmd_list() -> int:
    from warp_sphdem.scene.config import SceneError
    from warp_sphdem.scene.loading import builtin_scene_names
    from warp_sphdem.scene.loading import load_scene

    rows = []
    for name in builtin_scene_names():
        try:
            base = load_scene(name, resolution="auto", gpu=False)
        except SceneError as e:
            rows.append((name, "?", f"(invalid: {e})", ""))
            continue
        counts = []
        for preset in ["default"] + list(base.presets):
            ls = base if preset == "default" else load_scene(name, resolution=preset)
            counts.append(f"{preset}: {_count(ls.scene)}")
        rows.append((name, ",".join(base.scene.modules.active()), "; ".join(counts), base.scene.scene.description))
    w = max(len(r[0]) for r in rows) if rows else 4
    for name, mods, counts, desc in rows:
        print(f"{name:<{w}}  {desc}")
        print(f"{'':<{w}}  physics: {mods}")
        print(f"{'':<{w}}  particles: {counts}")
    return EXIT_OK


def _count(scene) -> str:
    from warp_sphdem.scene.builder import build_phase

    parts = []
    for phase in ("soil", "water"):
        if phase == "water" and not scene.modules.sph:
            continue
        n = len(build_phase(scene, phase)["position"])
        if n:
            parts.append(f"{phase} {n}")
    return " + ".join(parts) or "0"


def quiet_warp():
    """Silence Warp's start-up banner and module-load lines (warnings still show)."""
    import warp as wp

    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from warp_sphdem.scene.config import SceneError

    try:
        if args.command == "list":
            return _cmd_list()
        if args.command == "run":
            if args.scene is None and args.resume is None:
                raise SceneError("run: a SCENE (built-in name or .toml path) or --resume RUN_DIR is required")
            quiet_warp()
            from warp_sphdem.runner import RunOptions, run
            from warp_sphdem.parallel.launch import on_ranks

            res = on_ranks(args, run, RunOptions)
            if res is None:
                res = run(RunOptions(scene=args.scene, device=args.device, out=args.out, end_time=args.end_time,
                                     resolution=args.resolution, overrides=tuple(args.overrides), quiet=args.quiet,
                                     usd=args.usd, resume=args.resume))
            return res.exit_code
        if args.command == "export-usd":
            from warp_sphdem.io.usd import export_usd

            return export_usd(args.run_dir, stride=args.stride, fields=args.fields, ascii=args.ascii,
                              color_by=args.color_by)
        if args.command == "bench":
            quiet_warp()
            from warp_sphdem.bench.cli import run_bench

            return run_bench(args)
        if args.command == "validate":
            from warp_sphdem.validate import validate

            return validate(args.cases, device=args.device, resolution=args.resolution, out=args.out)
        if args.command == "render":
            from warp_sphdem.io.render import render_run

            return render_run(args.run_dir, field=args.field, slice_spec=args.slice, frames=args.frames)
    except SceneError as e:
        sys.stderr.write(f"warp-sphdem: error: {e}\n")
        return EXIT_BAD_INPUT
    except ModuleNotFoundError as e:
        if e.name in ("warp_sphdem.io.usd", "warp_sphdem.io.render"):
            sys.stderr.write(f"warp-sphdem: error: {args.command} is not available in this build\n")
            return EXIT_INTERNAL
        raise
    return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
