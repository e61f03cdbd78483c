"""The installed command from an unrelated directory: list and the free-fall run with its outputs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

import warp_sphdem

SUMMARY_KEYS = {"scene", "device", "warp_version", "particles", "modules", "steps", "sim_time", "wall_time",
                "particle_steps_per_s", "metrics"}


def _cli(args, cwd):
    # the package these tests imported, wherever it was imported from (a checkout or the installed one)
    env = dict(os.environ, PYTHONPATH=str(Path(warp_sphdem.__file__).resolve().parents[1]))
    return subprocess.run([sys.executable, "-m", "warp_sphdem", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env=env)


def test_list_names_builtin_scenes(tmp_path):
    r = _cli(["list"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "free-fall" in r.stdout and "physics:" in r.stdout and "particles:" in r.stdout


def test_free_fall_run_outputs(tmp_path):
    r = _cli(["run", "free-fall", "--device", "cpu", "--quiet"], tmp_path)
    assert r.returncode == 0, r.stderr
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1
    out = runs[0]
    for name in ("scene.toml", "frames.h5", "summary.json"):
        assert (out / name).exists(), name
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert s["scene"] == "free-fall" and s["device"] == "cpu" and s["particles"]["soil"] > 0
    assert s["modules"] == ["gravity"]
    assert s["sim_time"] > 0 and s["steps"] > 0
    # float32 positions over ~1 m: round-off only; a wrong integrator would be off by g dt t / 2 ~ mm
    assert s["metrics"]["max_position_error_m"] < 2e-5
    with h5py.File(out / "frames.h5", "r") as f:
        frames = sorted(f["frames"])
        assert len(frames) == s["frames"] >= 2
        last = f["frames"][frames[-1]]
        assert abs(last.attrs["time"] - s["sim_time"]) < 1e-9
        assert last["soil"]["position"].shape == (s["particles"]["soil"], 3)
        assert last["soil"]["position"].dtype == np.float32


def test_resolved_scene_reruns(tmp_path):
    out = tmp_path / "a"
    r = _cli(["run", "free-fall", "--device", "cpu", "--quiet", "--resolution", "ci", "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr
    r2 = _cli(["run", str(out / "scene.toml"), "--device", "cpu", "--quiet", "--out", str(tmp_path / "b")],
              tmp_path)
    assert r2.returncode == 0, r2.stderr
    a = json.loads((out / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["steps"] == b["steps"] and a["metrics"] == b["metrics"]


def test_out_folder_not_overwritten(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    r = _cli(["run", "free-fall", "--device", "cpu", "--quiet", "--out", str(out)], tmp_path)
    assert r.returncode == 2 and "--out" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_run_end_prints_key_results_and_the_commands_to_see_them(tmp_path):
    out = tmp_path / "gc"
    r = _cli(["run", "ground-collapse", "--device", "cpu", "--resolution", "ci", "--end-time", "0.05",
              "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    m = s["metrics"]
    lines = r.stdout.splitlines()
    res = lines[lines.index("results:") + 1:]
    assert res[0] == (f"  soil discharged: {m['discharged_soil_final_kg'] * 1e3:.3g} g of "
                      f"{m['initial_soil_kg'] * 1e3:.3g} g")
    for label in ("water discharged", "cavity width", "cavity roof height", "surface settlement", "roof collapses"):
        assert any(x.startswith(f"  {label}: ") for x in res), label
    assert f"  roof collapses: {m['roof_collapse_count']}" in res
    assert f"warp-sphdem render {out}" in r.stdout and f"warp-sphdem export-usd {out}" in r.stdout
    q = _cli(["run", "free-fall", "--device", "cpu", "--resolution", "ci", "--quiet", "--out", str(tmp_path / "q")],
             tmp_path)
    assert q.returncode == 0 and q.stdout == ""
