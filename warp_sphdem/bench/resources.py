"""Registers, local-memory frame and theoretical occupancy of every device kernel, without a GPU.

Each module of ``warp_sphdem.kernels`` (and the contact kernel its factory builds) is compiled ahead of
time for one CUDA architecture with Warp's NVRTC (``wp.compile_aot_module``: no driver needed); the
cubin's ``.nv.info`` attributes give the registers per thread (EIATTR_REGCOUNT) and the stack frame per
thread, where spills go (EIATTR_FRAME_SIZE), its ``.nv.shared.<kernel>`` sections the static shared memory;
the SM limits of the architecture then give the theoretical occupancy at the launch's block size. Counts
are for the NVRTC of the installed Warp; another version may allocate a few registers differently.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
import struct
import sys
import tempfile
from pathlib import Path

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

KERNELS_PACKAGE = "warp_sphdem.kernels"


def kernel_modules(packages: bool = True, skip_broken: bool = False) -> list:
    """Every module of ``warp_sphdem.kernels``, imported, as (name without the package prefix, module);
    ``packages=False`` leaves out the packages around the modules, ``skip_broken`` the modules whose
    import fails."""
    import warp_sphdem.kernels as pkg

    out = []
    for info in pkgutil.walk_packages(pkg.__path__, prefix=KERNELS_PACKAGE + "."):
        try:
            mod = importlib.import_module(info.name)
        except Exception:
            if not skip_broken:
                raise
            continue
        if packages or not getattr(mod, "__path__", None):
            out.append((info.name.removeprefix(KERNELS_PACKAGE + "."), mod))
    return out


def default_contact_module():
    """The module of the contact kernel that the DEM solver builds by default (the kernel is made by a
    factory, a closure over its compile-time options), or None where the kernel is no factory."""
    from warp_sphdem.kernels.solvers.dem import contact as dc

    factory = getattr(dc, "contact_forces_kernel", None)
    if callable(factory) and not hasattr(factory, "module"):
        return factory().module
    return None


def _sections(data: bytes):
    """The section headers of an ELF file (names resolved) and a reader of its string tables."""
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


def short_name(symbol: str) -> str:
    """A cubin kernel symbol without Warp's hash and suffix (and the contact factory's closure prefix)."""
    name = symbol.removesuffix("_cuda_kernel_forward")
    name = name.replace("contact_forces_kernel__locals__", "")
    head, _, tail = name.rpartition("_")
    return head if len(tail) == 8 else name


def resource_rows(arch: int = 90, block_dim: int = 256, log=None) -> list[dict]:
    """One row per kernel: ``module``, ``kernel``, ``registers``, ``frame_bytes``, ``shared_bytes``,
    ``blocks_per_sm``, ``occupancy``, ``limited_by``. A module that does not compile is reported to ``log``
    (default: stderr) and left out."""
    import warp as wp

    log = log or (lambda m: print(m, file=sys.stderr))
    targets = kernel_modules(packages=False)
    contact = default_contact_module()
    if contact is not None:
        targets.append(("dem_contact", contact))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, mod in targets:
            try:
                paths = wp.compile_aot_module(mod, arch=arch, module_dir=tmp, use_ptx=False)
            except Exception as e:  # a module without kernels, or one that does not compile for CUDA
                log(f"  {label}: not compiled ({str(e).splitlines()[0][:80]})")
                continue
            for path in paths:
                for sym, res in sorted(cubin_resources(path).items()):
                    if label != "dem_contact" and "contact_forces_kernel__locals__" in sym:
                        continue  # the factory's kernel is listed under its own label
                    rows.append(dict(module=label, kernel=short_name(sym), **res,
                                     **occupancy(res["registers"], res["shared_bytes"], block_dim, arch)))
    return rows
