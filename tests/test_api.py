"""The public Python API: the README's example runs as written, and ``warp_sphdem.__all__`` names what it
says (lazily: importing the package does not load Warp)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import warp_sphdem

ROOT = Path(__file__).resolve().parents[1]
MARKER = "<!-- python-api -->"

# The README's "Python API" example, verbatim (README.md holds it after the marker above).
SNIPPET = '''\
import warp_sphdem as ws

loaded = ws.load_scene("dam-break", resolution="ci")  # a built-in scene's name or a .toml path
sim = ws.Simulation(loaded.scene, "cpu")  # model, state and solvers on one device
sim.advance(10)  # ten steps of sim.dt seconds
water = sim.numpy("water")  # field name -> host array; rows in cell order, id = regions' index
print(f"t = {sim.time:.4f} s, max pressure {water['pressure'].max():.1f} Pa")
result = ws.run(ws.RunOptions("dam-break", resolution="ci", end_time=0.05, out="runs/dam-break"))
print(result.exit_code, sorted(p.name for p in result.out_dir.iterdir()))
'''


def readme_snippet(text: str):
    """The ```python block after the marker, or None where the README has none."""
    i = text.find(MARKER)
    if i < 0:
        return None
    m = re.match(r"\s*```python\n(.*?)```", text[i + len(MARKER):], re.S)
    return m.group(1) if m else None


def test_snippet_is_short():
    assert len(SNIPPET.strip().splitlines()) < 10


def test_readme_shows_the_snippet():
    readme = ROOT / "README.md"
    block = readme_snippet(readme.read_text()) if readme.exists() else None
    if block is None:
        pytest.skip(f"README.md has no {MARKER} python block")
    assert block.strip() == SNIPPET.strip()


def test_readme_snippet_finder():
    text = f"# x\n{MARKER}\n```python\nimport a\nb = 1\n```\nmore\n"
    assert readme_snippet(text) == "import a\nb = 1\n"
    assert readme_snippet("no marker") is None


def test_snippet_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the example writes runs/dam-break under the working folder
    ns: dict = {}
    exec(compile(SNIPPET, "README.md", "exec"), ns)
    sim, water, result = ns["sim"], ns["water"], ns["result"]
    assert sim.step_count == 10 and sim.time == pytest.approx(10 * sim.dt, rel=1e-12)
    n = sim.particle_counts()["water"]
    assert n > 0 and water["position"].shape == (n, 3) and water["velocity"].shape == (n, 3)
    assert water["id"].shape == (n,) and np.all(np.isfinite(water["position"]))
    # dam-break: the column has started to fall and its base is under hydrostatic pressure
    assert water["velocity"][:, 2].min() < 0.0 and water["pressure"].max() > 0.0
    assert result.exit_code == 0 and result.summary["status"] == "completed"
    assert result.out_dir == Path("runs/dam-break")
    assert {"checkpoint.h5", "frames.h5", "scene.toml", "summary.json"} <= {p.name for p in (tmp_path / "runs/dam-break").iterdir()}
    assert result.summary["sim_time"] == pytest.approx(0.05, abs=1e-9)
    assert "0 ['checkpoint.h5', 'frames.h5', 'scene.toml', 'summary.json']" in capsys.readouterr().out


def test_numpy_names_a_missing_phase_or_field():
    from warp_sphdem.scene.loading import load_scene

    sim = warp_sphdem.Simulation(load_scene("free-fall", resolution="ci").scene, "cpu", log=lambda m: None)
    soil = sim.numpy("soil", ["position", "mass"])
    assert sorted(soil) == ["mass", "position"] and soil["mass"].dtype == np.float32
    with pytest.raises(KeyError, match="water"):
        sim.numpy("water")
    with pytest.raises(KeyError, match="pressure"):
        sim.numpy("soil", ["pressure"])


def test_all_names_resolve():
    for name in warp_sphdem.__all__:
        assert getattr(warp_sphdem, name) is not None
    assert warp_sphdem.Simulation.__module__ == "warp_sphdem.simulation"
    assert warp_sphdem.run.__module__ == "warp_sphdem.runner"
    assert set(warp_sphdem.__all__) <= set(dir(warp_sphdem))
    with pytest.raises(AttributeError):
        warp_sphdem.no_such_name  # noqa: B018


def test_import_is_light():
    code = "import sys, warp_sphdem; print('warp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
