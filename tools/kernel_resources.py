"""Registers, local-memory frame and theoretical occupancy of every device kernel, without a GPU.

The table of ``warp_sphdem.bench.resources`` (ahead-of-time cubins of Warp's NVRTC for one CUDA
architecture: no driver needed). It answers "what limits a latency-bound kernel" before a GPU run, and
"did a change add registers" after one; the runtime effect still has to be measured (``warp-sphdem
bench``). Counts are for the NVRTC of the installed Warp; another version may allocate a few registers
differently.

    python tools/kernel_resources.py                      # sm_90 (H100 / H200), block 256
    python tools/kernel_resources.py --arch 80 --json kernel-resources-sm80.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, not an installed one

from warp_sphdem.bench.resources import SM_LIMITS, resource_rows  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90, choices=sorted(SM_LIMITS))
    ap.add_argument("--block-dim", type=int, default=256, help="threads per block of the launches (Warp's default 256)")
    ap.add_argument("--json", default=None, help="write the table here as JSON")
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    wp.init()
    rows = resource_rows(args.arch, args.block_dim)
    print(f"sm_{args.arch}, block {args.block_dim}, Warp {wp.__version__}")
    print(f"{'module':<42} {'kernel':<34} {'regs':>5} {'frame B':>8} {'smem B':>7} {'blocks/SM':>9} {'occupancy':>9}  limit")
    for r in rows:
        print(f"{r['module'][:42]:<42} {r['kernel'][:34]:<34} {r['registers']:>5} {r['frame_bytes']:>8} "
              f"{r['shared_bytes']:>7} {r['blocks_per_sm']:>9} {r['occupancy']:>9.3f}  {r['limited_by']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(dict(arch=args.arch, block_dim=args.block_dim, warp_version=wp.__version__,
                                                   command="python tools/kernel_resources.py " + " ".join(argv or sys.argv[1:]),
                                                   kernels=rows), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
