"""Quick-look PNG cross-sections (`warp-sphdem render`)."""

import sys

import numpy as np
import pytest

from warp_sphdem.cli import main
from warp_sphdem.io.render import parse_frames
from warp_sphdem.runner import RunOptions, run

matplotlib = pytest.importorskip("matplotlib")

SCENE = """
[scene]
name = "slab-ballistic"
[modules]
gravity = true
[domain]
lo = [0.0, 0.0, 0.0]
hi = [0.06, 0.02, 0.08]
outlet = { shape = "rect", center = [0.03, 0.01], size = [0.02, 0.02] }
[time]
end = 0.06
output_interval = 0.02
dt = 0.001
[[regions]]
phase = "soil"
shape = "box"
lo = [0.003, 0.007, 0.04]
hi = [0.057, 0.013, 0.076]
spacing = 0.003
velocity = [0.0, 0.0, -0.3]
"""


@pytest.fixture(scope="module")
def slab_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("render")
    (d / "slab.toml").write_text(SCENE)
    res = run(RunOptions(scene=str(d / "slab.toml"), device="cpu", out=str(d / "run"), quiet=True))
    assert res.exit_code == 0
    return res.out_dir


def _read_png(path):
    from matplotlib.image import imread

    return imread(path)


def test_render_default_slice_png(slab_run):
    assert main(["render", str(slab_run)]) == 0
    pngs = sorted((slab_run / "render").glob("vz_*.png"))
    assert len(pngs) == 4  # frames at 0, 0.02, 0.04, 0.06 s
    img = _read_png(pngs[-1])
    h, w = img.shape[:2]
    assert w >= 600 and h >= 300
    rgb = np.round(img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    colours = np.unique(rgb, axis=0)
    assert len(colours) > 50  # particles, colour bar, text: not a blank page
    nonwhite = np.mean(np.any(rgb < 250, axis=1))
    assert 0.05 < nonwhite < 0.95
    # the particles sit at t = 0.06 s where v_z = -0.3 - 9.81 * 0.06 m/s: warm colours (falling) in the plot
    reds = np.mean((rgb[:, 0].astype(int) - rgb[:, 2]) > 60)
    assert reds > 0.01


def test_render_field_slice_frames(slab_run):
    assert main(["render", str(slab_run), "--field", "speed", "--slice", "y=0.010", "--frames", "0,2"]) == 0
    names = sorted(p.name for p in (slab_run / "render").glob("speed_*.png"))
    assert names == ["speed_yp0.01_000000.png", "speed_yp0.01_000002.png"]


def test_render_bad_input(slab_run, capsys):
    assert main(["render", str(slab_run), "--field", "pressure"]) == 2  # not written by this run
    assert main(["render", str(slab_run), "--field", "colour"]) == 2
    assert main(["render", str(slab_run), "--slice", "w=3"]) == 2
    assert main(["render", str(slab_run), "--frames", "99"]) == 2
    err = capsys.readouterr().err
    assert "pressure" in err and "allowed" in err


def test_render_without_matplotlib(slab_run, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    assert main(["render", str(slab_run)]) == 2
    assert "pip install warp-sphdem[viz]" in capsys.readouterr().err


def test_parse_frames():
    assert parse_frames(None, 3) == [0, 1, 2]
    assert parse_frames(None, 11) == [0, 2, 4, 6, 8, 10]
    assert parse_frames("0:10:4", 11) == [0, 4, 8]
    assert parse_frames("-1", 11) == [10]
    assert parse_frames("all", 2) == [0, 1]
