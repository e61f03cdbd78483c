"""The kernel resources (``warp_sphdem.bench.resources``, the table of tools/kernel_resources.py): registers
and spill frames from an ahead-of-time cubin (no GPU needed), occupancy from the SM limits."""

import inspect

import pytest
import warp as wp

from warp_sphdem.bench import resources as kr

# Warp >= 1.20 takes a per-kernel register cap
_HAS_MAXNREG = "cuda_max_registers" in inspect.signature(wp.kernel).parameters


@wp.kernel(module="unique")
def _light(a: wp.array(dtype=float)):
    i = wp.tid()
    a[i] = a[i] * 2.0


@wp.func
def _heavy_body(a: wp.array(dtype=wp.vec4), out: wp.array(dtype=float), i: int):
    # 8 live vec4 chains: more registers than a 32-register cap holds, so the capped build must spill
    n = a.shape[0]
    acc = wp.vec4()
    x0 = a[(i + 1) % n]
    x1 = a[(i + 2) % n]
    x2 = a[(i + 3) % n]
    x3 = a[(i + 4) % n]
    x4 = a[(i + 5) % n]
    x5 = a[(i + 6) % n]
    x6 = a[(i + 7) % n]
    x7 = a[(i + 8) % n]
    for k in range(n):
        y = a[k]
        x0 = x0 * y[0] + y
        x1 = x1 * y[1] + x0
        x2 = x2 * y[2] + x1
        x3 = x3 * y[3] + x2
        x4 = x4 * y[0] + x3
        x5 = x5 * y[1] + x4
        x6 = x6 * y[2] + x5
        x7 = x7 * y[3] + x6
    acc = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7
    out[i] = wp.dot(acc, acc) + wp.dot(x0, x7) + wp.dot(x1, x6) + wp.dot(x2, x5) + wp.dot(x3, x4)


@wp.kernel(module="unique")
def _heavy(a: wp.array(dtype=wp.vec4), out: wp.array(dtype=float)):
    _heavy_body(a, out, wp.tid())


_heavy_capped = None
if _HAS_MAXNREG:
    @wp.kernel(module="unique", cuda_max_registers=32)
    def _heavy_capped(a: wp.array(dtype=wp.vec4), out: wp.array(dtype=float)):
        _heavy_body(a, out, wp.tid())


def _compile(kernel, tmp_path):
    try:
        paths = wp.compile_aot_module(kernel.module, arch=90, module_dir=str(tmp_path), use_ptx=False)
    except Exception as e:  # a Warp build without NVRTC
        pytest.skip(f"no CUDA compiler in this Warp: {str(e).splitlines()[0]}")
    res = kr.cubin_resources(paths[0])
    (only,) = res.values()  # module="unique": one kernel a module
    return only


def test_register_count_and_cap_from_the_cubin(tmp_path):
    light = _compile(_light, tmp_path / "light")
    assert 4 <= light["registers"] <= 32 and light["frame_bytes"] == 0
    heavy = _compile(_heavy, tmp_path / "free")
    assert heavy["registers"] > 40
    if _HAS_MAXNREG:
        capped = _compile(_heavy_capped, tmp_path / "capped")
        assert capped["registers"] <= 32 and capped["frame_bytes"] > 0


def test_occupancy_from_the_sm_limits():
    # sm_90: 65536 registers, 2048 threads a SM; 256-thread blocks
    assert kr.occupancy(32, 0, 256)["blocks_per_sm"] == 8 and kr.occupancy(32, 0, 256)["limited_by"] == "threads"
    assert kr.occupancy(127, 0, 256)["blocks_per_sm"] == 2  # 128 x 32 x 8 warps = 32768 a block
    assert kr.occupancy(183, 0, 256)["blocks_per_sm"] == 1
    assert kr.occupancy(64, 0, 256)["occupancy"] == 0.5
    assert kr.occupancy(32, 100_000, 256)["blocks_per_sm"] == 2  # shared memory bound


def test_short_kernel_names():
    assert kr.short_name("integrate_1592d51a_cuda_kernel_forward") == "integrate"
    assert kr.short_name("contact_forces_kernel__locals__contact_forces_28a6f4c7_cuda_kernel_forward") == \
        "contact_forces"
