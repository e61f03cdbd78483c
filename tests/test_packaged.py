"""The installed package carries the data its metrics and validation cases need: a wheel of this tree,
installed into a folder of its own, runs the dam break (which compares with the Martin & Moyce table) and
a validation case from an empty folder."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_runs_dam_break_and_validate_from_an_empty_folder(tmp_path):
    src, wheels, site, work = tmp_path / "src", tmp_path / "wheels", tmp_path / "site", tmp_path / "empty"
    work.mkdir()
    # the wheel is built from a copy of what pyproject.toml packages: no build/ folder left in the tree, and
    # none of its stale files in the wheel
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "results-*.json")
    for name in ("warp_sphdem", "kernels", "scenes", "validation"):
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    r = subprocess.run(pip + ["wheel", str(src), "--no-deps", "-w", str(wheels)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    (whl,) = wheels.glob("warp_sphdem-*.whl")
    r = subprocess.run(pip + ["install", "--no-deps", "--target", str(site), str(whl)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    env = dict(os.environ, PYTHONPATH=str(site))

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "warp_sphdem", *args], cwd=work, env=env, capture_output=True,
                              text=True, timeout=300)

    r = subprocess.run([sys.executable, "-c", "import warp_sphdem; print(warp_sphdem.__file__)"], cwd=work, env=env,
                       capture_output=True, text=True)
    assert Path(r.stdout.strip()).is_relative_to(site), r.stdout  # the wheel's copy, not this tree

    r = cli("run", "dam-break", "--device", "cpu", "--resolution", "ci", "--quiet", "--out", "db")
    assert r.returncode == 0, r.stderr
    m = json.loads((work / "db" / "summary.json").read_text())["metrics"]
    assert m["front_points_compared"] == 15 and 0.0 < m["front_rms_error"] < 0.2

    r = cli("validate", "--help")
    assert r.returncode == 0 and "--resolution" in r.stdout
    r = cli("validate", "slope", "--device", "cpu")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((work / "validation" / "results-cpu.json").read_text())
    assert doc["passed"] and doc["cases"][0]["case"] == "slope"
