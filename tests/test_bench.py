"""``warp-sphdem bench``: the results file's format, the poured packing, the Nsight Compute parser."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from warp_sphdem.bench.ncu import ncu_summary, parse_ncu_csv
from warp_sphdem.bench.results import merge_results
from warp_sphdem.bench.scenes import D, loose_random, tile_packing
from warp_sphdem.bench.timing import kernel_label, kernel_module_map
from warp_sphdem.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_bench_dem_on_the_cpu_writes_the_results_file(tmp_path):
    out = tmp_path / "results"
    rc = main(["bench", "--only", "dem", "--sizes", "1000", "--device", "cpu", "--out", str(out), "--seconds", "0.2",
               "--settle-time", "0.2", "--cache", str(tmp_path / "cache"), "--quiet"])
    assert rc == 0
    doc = json.loads((out / "cpu.json").read_text())
    for key in ("device", "device_name", "warp_version", "copy_bandwidth_bytes_per_s", "date", "command", "results"):
        assert key in doc
    assert doc["device"] == "cpu" and doc["copy_bandwidth_bytes_per_s"] > 1e8
    rows = {r["name"]: r for r in doc["results"]}
    assert set(rows) == {f"dem-{p}-{c}-1000" for p in ("poured", "lattice") for c in ("dry", "cohesion")}
    for r in rows.values():
        assert r["particle_steps_per_s"] > 0 and 500 < r["bytes_per_particle"] < 1e5
        assert r["commit"] and r["date"] and r["packing"] in ("poured", "lattice")
        assert r["steps"] >= 2 * r["chunk_steps"] and not r["diverged"]
        assert r["wall_s_per_sim_s"] == pytest.approx(r["wall_s"] / (r["steps"] * r["dt"]))
        # every grain of either packing rests on others: contacts (walls included) and list entries per grain
        assert 2.0 < r["contacts_per_grain"] < 8.0
        assert r["list_entries_per_grain"] >= r["contacts_per_grain"] - 1.0
    poured = rows["dem-poured-dry-1000"]
    # a frictional pour settles to a random loose-to-dense packing (a narrow walled column: below 0.64)
    assert 0.45 < poured["tile_solid_fraction"] < 0.64
    assert poured["particles"] > 900


def test_bench_bad_group_is_refused_with_exit_2(tmp_path, capsys):
    rc = main(["bench", "--only", "dem,warp", "--device", "cpu", "--out", str(tmp_path / "r")])
    assert rc == 2
    assert "--only" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_loose_random_placement_has_no_overlaps_and_stays_in_the_box():
    pts = loose_random(8, 8, 12, D, np.random.default_rng(3))
    assert 0.15 < len(pts) * np.pi / 6 * D ** 3 / (8 * 8 * 12 * D ** 3) < 0.4
    dist = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= D * (1 - 1e-9)
    assert pts.min() >= 0.5 * D - 1e-12 and np.all(pts.max(0) <= np.array([8, 8, 12]) * D - 0.5 * D + 1e-12)


def test_tiled_copies_do_not_overlap_across_their_faces():
    pts = loose_random(5, 5, 6, D, np.random.default_rng(4))
    tile = {"points": pts, "width_m": 5 * D}
    tiled, kx, ky = tile_packing(tile, 4 * len(pts))
    assert (kx, ky) == (2, 2) and len(tiled) == 4 * len(pts)
    dist = np.sqrt(((tiled[:, None, :] - tiled[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= D * (1 - 1e-9)


NCU_CSV = '''==PROF== Connected to process 123
"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream","Block Size","Grid Size","Device","CC","Section Name","Metric Name","Metric Unit","Metric Value"
"0","1","python","h","contact_forces_kernel__locals__contact_forces_1a2b3c4d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","dram__bytes_read.sum","byte","2,000,000"
"0","1","python","h","contact_forces_kernel__locals__contact_forces_1a2b3c4d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","dram__bytes_write.sum","byte","1,000,000"
"0","1","python","h","contact_forces_kernel__locals__contact_forces_1a2b3c4d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","gpu__time_duration.sum","nsecond","1000"
"1","1","python","h","integrate_0badf00d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","dram__bytes_read.sum","Kbyte","500"
"1","1","python","h","integrate_0badf00d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","dram__bytes_write.sum","byte","500000"
"1","1","python","h","integrate_0badf00d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","gpu__time_duration.sum","usecond","2"
"2","1","python","h","contact_forces_kernel__locals__contact_forces_1a2b3c4d_cuda_kernel_forward","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0","Command line profiler metrics","gpu__time_duration.sum","nsecond","1000"
'''


def test_ncu_csv_per_kernel_bytes_time_and_roofline():
    k = parse_ncu_csv(NCU_CSV)
    contact = k["contact_forces_kernel__locals__contact_forces"]
    assert contact["launches"] == 2 and contact["time_s"] == pytest.approx(2e-6)
    assert contact["dram_read_bytes"] == 2e6 and contact["dram_write_bytes"] == 1e6
    integ = k["integrate"]
    assert integ["dram_read_bytes"] == pytest.approx(5e5) and integ["time_s"] == pytest.approx(2e-6)
    s = ncu_summary(k, copy_bw=3e12, steps=2)
    # contact: 3 MB in 2 us = 1.5 TB/s, half of 3 TB/s; integrate: 1 MB in 2 us
    assert s["ncu_kernels"]["contact_forces_kernel__locals__contact_forces"]["roofline_fraction"] == pytest.approx(0.5)
    assert s["ncu_kernels"]["integrate"]["roofline_fraction"] == pytest.approx(1e6 / 2e-6 / 3e12)
    assert s["ncu_roofline_fraction"] == pytest.approx(4e6 / 4e-6 / 3e12)
    assert s["ncu_kernels"]["integrate"]["ms_per_step"] == pytest.approx(1e-3)
    assert parse_ncu_csv("==PROF== no kernels were profiled") == {}
    short = parse_ncu_csv(NCU_CSV.replace('"nsecond"', '"ns"').replace('"usecond"', '"us"').replace('"Kbyte"', '"KB"'))
    assert short == k
    with pytest.raises(ValueError, match="unknown unit 'cycle'"):
        parse_ncu_csv(NCU_CSV.replace('"nsecond"', '"cycle"'))


def test_kernel_names_map_to_their_modules():
    assert kernel_label("integrate_1592d51a_cuda_kernel_forward") == "integrate"
    assert kernel_label("contact_forces_kernel__locals__contact_forces_28a6f4c7_cuda_kernel_forward") == \
        "contact_forces_kernel__locals__contact_forces"
    mods = kernel_module_map()
    assert mods["integrate"] == "solvers.dem.integrate" and mods["retire_and_check"] == "guard"


def _results(path, rows, command=None):
    path.write_text(json.dumps(dict(device="cpu", device_name="cpu", date="d", results=rows,
                                    command=command or f"warp-sphdem bench --only {path.stem}")))
    return path


def test_merge_keeps_every_name_and_the_later_row(tmp_path):
    a = _results(tmp_path / "a.json", [dict(name="x", v=1), dict(name="y", v=1)])
    b = _results(tmp_path / "b.json", [dict(name="y", v=2), dict(name="z", v=2)])
    out = tmp_path / "out" / "cpu.json"
    r = subprocess.run([sys.executable, "-m", "warp_sphdem.bench", "--merge", str(a), str(b), "-o", str(out)],
                       capture_output=True, text=True, cwd=str(ROOT), timeout=120)
    assert r.returncode == 0, r.stderr
    rows = {x["name"]: x["v"] for x in json.loads(out.read_text())["results"]}
    assert rows == {"x": 1, "y": 2, "z": 2}
    # the header names every command behind the rows, each once
    assert json.loads(out.read_text())["command"] == "warp-sphdem bench --only a; warp-sphdem bench --only b"
    again = tmp_path / "again.json"
    merge_results([out, b], again)
    assert json.loads(again.read_text())["command"] == "warp-sphdem bench --only a; warp-sphdem bench --only b"
    other = tmp_path / "gpu.json"
    other.write_text(json.dumps(dict(device_name="GPU", results=[])))
    with pytest.raises(ValueError):
        merge_results([a, other], tmp_path / "bad.json")


def _suite(*args):
    return subprocess.run([sys.executable, str(ROOT / "tools" / "bench_suite.py"), *args], capture_output=True,
                          text=True, cwd=str(ROOT), timeout=120)


def test_bench_suite_holds_the_published_cases_and_shrinks_them_for_a_cpu():
    full = _suite("--list")
    assert full.returncode == 0, full.stderr
    for case in ("main", "dem-4e6", "isph-4e6", "coupled-4e6", "ncu", "scaling", "scaling-5e7", "memory"):
        assert any(line.split()[0] == case for line in full.stdout.splitlines()), case
    assert "--main-resolution seed" in full.stdout and "--sizes 5e7" in full.stdout
    small = _suite("--list", "--small")
    assert small.returncode == 0 and small.stdout.count("\n") == full.stdout.count("\n")
    commands = " ".join(line.split("warp-sphdem bench", 1)[1] + " " for line in small.stdout.splitlines())
    for big in (" 4e6 ", " 1e6 ", "1e6,", " 1.6e7 ", " 5e7 ", " 1e8 ", " seed "):
        assert big not in commands, big
    bad = _suite("--list", "--only", "main,nope")
    assert bad.returncode == 2 and "nope" in bad.stderr and "allowed: main" in bad.stderr
