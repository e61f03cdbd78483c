"""Registers, local-memory frame and theoretical occupancy of every device kernel, without a GPU.

Compiles each module of ``warp_sphdem.kernels`` (and the contact kernel its factory builds) ahead of time for one
CUDA architecture with Warp's NVRTC (``wp.compile_aot_module``: no driver needed), reads the cubin's
``.nv.info`` attributes (EIATTR_REGCOUNT: registers per thread; EIATTR_FRAME_SIZE: stack frame per thread,
where spills go; static shared memory from the ``.nv.shared.<kernel>`` sections) and derives the
theoretical occupancy at the launch's block size from the SM limits of that architecture. It answers
"what limits a latency-bound kernel" before a GPU run, and "did a change add registers" after one; the
runtime effect still has to be measured (``warp-sphdem bench``). Counts are for the NVRTC of the installed
Warp; another version may allocate a few registers differently.

    python tools/kernel_resources.py                      # sm_90 (H100 / H200), block 256
    python tools/kernel_resources.py --arch 80 --json kernel-resources-sm80.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import pkgutil
import struct
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, not an installed one

# per-SM limits (CUDA C Programming Guide, "Compute capabilities" table): registers, threads, blocks,
# shared memory bytes usable by blocks, register allocation unit per warp
SM_LIMITS = {
    80: dict(regs=65536, threads=2048, blocks=32, smem=167936, reg_unit=256),
    86: dict(regs=65536, threads=1536, blocks=16, smem=101376, reg_unit=256),
    89: dict(regs=65536, threads=1536, blocks=24, smem=101376, reg_unit=256),
    90: dict(regs=65536, threads=2048, blocks=32, smem=232448, reg_unit=256),
}

EIATTR_FRAME_SIZE = 0x11
EIATTR_REGCOUNT = 0x2F


def _sections(data: bytes):
    shoff = struct.unpack_from("<Q", data, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    shs = []
    for i in range(shnum):
        name, typ, _f, _a, off, size, link, _i, _al, _es = struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize)
        shs.append(dict(name=name, type=typ, off=off, size=size, link=link))

    def cstr(base, o):
        return data[base + o:data.index(b"\0", base + o)].decode()

    for s in shs:
        s["name"] = cstr(shs[shstrndx]["off"], s["name"])
    return shs, cstr


def cubin_resources(path: str | Path) -> dict:
    """{kernel symbol: {"registers", "frame_bytes", "shared_bytes"}} from a cubin (ELF) file."""
    data = Path(path).read_bytes()
    shs, cstr = _sections(data)
    symtab = next(s for s in shs if s["type"] == 2)  # SHT_SYMTAB
    strtab = shs[symtab["link"]]

    def symname(i):
        return cstr(strtab["off"], struct.unpack_from("<I", data, symtab["off"] + 24 * i)[0])

    out: dict[str, dict] = {}
    for s in shs:
        if s["name"] != ".nv.info":
            continue
        p, end = s["off"], s["off"] + s["size"]
        while p < end:
            fmt, attr = data[p], data[p + 1]
            if fmt == 0x04:  # EIFMT_SVAL: u16 length, then (symbol index, value) for these attributes
                ln = struct.unpack_from("<H", data, p + 2)[0]
                if attr in (EIATTR_REGCOUNT, EIATTR_FRAME_SIZE):
                    sym, val = struct.unpack_from("<II", data, p + 4)
                    rec = out.setdefault(symname(sym), dict(registers=0, frame_bytes=0, shared_bytes=0))
                    rec["registers" if attr == EIATTR_REGCOUNT else "frame_bytes"] = val
                p += 4 + ln
            elif fmt == 0x03:  # EIFMT_HVAL
                p += 4
            elif fmt == 0x02:  # EIFMT_BVAL
                p += 3
            else:  # EIFMT_NVAL
                p += 2
    for s in shs:
        if s["name"].startswith(".nv.shared.") and s["name"][11:] in out:
            out[s["name"][11:]]["shared_bytes"] = s["size"]
    return {k: v for k, v in out.items() if k.endswith("_cuda_kernel_forward")}


def occupancy(registers: int, shared_bytes: int, block_dim: int, arch: int = 90) -> dict:
    """Theoretical occupancy (resident warps / maximum) of one kernel at ``block_dim`` threads a block."""
    lim = SM_LIMITS[arch]
    warps = math.ceil(block_dim / 32)
    reg_warp = math.ceil(max(registers, 1) * 32 / lim["reg_unit"]) * lim["reg_unit"]
    by_regs = (lim["regs"] // reg_warp) // warps
    by_threads = lim["threads"] // (warps * 32)
    by_smem = lim["smem"] // shared_bytes if shared_bytes else lim["blocks"]
    blocks = min(by_regs, by_threads, by_smem, lim["blocks"])
    # ties go to the first: at full occupancy the thread limit is the one that binds
    limiter = next(name for name, b in (("threads", by_threads), ("blocks", lim["blocks"]), ("registers", by_regs),
                                        ("shared", by_smem)) if b == blocks)
    return dict(blocks_per_sm=blocks, occupancy=blocks * warps * 32 / lim["threads"], limited_by=limiter)


def _short(symbol: str) -> str:
    name = symbol.removesuffix("_cuda_kernel_forward")
    name = name.replace("contact_forces_kernel__locals__", "")
    head, _, tail = name.rpartition("_")
    return head if len(tail) == 8 else name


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
    import warp_sphdem.kernels as pkg
    from warp_sphdem.kernels.solvers.dem import contact as dc

    targets = []
    for info in pkgutil.walk_packages(pkg.__path__, prefix="warp_sphdem.kernels."):
        mod = importlib.import_module(info.name)
        if not getattr(mod, "__path__", None):  # modules, not the packages around them
            targets.append((info.name.removeprefix("warp_sphdem.kernels."), mod))
    # the contact kernel is made by a factory (a closure over its compile-time options): the one the
    # solver builds by default
    factory = getattr(dc, "contact_forces_kernel", None)
    if callable(factory) and not hasattr(factory, "module"):
        targets.append(("dem_contact", factory().module))

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, mod in targets:
            try:
                paths = wp.compile_aot_module(mod, arch=args.arch, module_dir=tmp, use_ptx=False)
            except Exception as e:  # a module without kernels, or one that does not compile for CUDA
                print(f"  {label}: not compiled ({str(e).splitlines()[0][:80]})", file=sys.stderr)
                continue
            for path in paths:
                for sym, res in sorted(cubin_resources(path).items()):
                    if label != "dem_contact" and "contact_forces_kernel__locals__" in sym:
                        continue  # the factory's kernel is listed under its own label
                    rows.append(dict(module=label, kernel=_short(sym), **res,
                                     **occupancy(res["registers"], res["shared_bytes"], args.block_dim, args.arch)))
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
