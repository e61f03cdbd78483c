"""Bad scene input: every mistake gives exit code 2, a one-line message naming the key, no traceback,
and no output folder."""

import textwrap

import pytest

from warp_sphdem.cli import main
from warp_sphdem.scene.config import SceneError
from warp_sphdem.scene.config import deep_merge
from warp_sphdem.scene.config import parse_override
from warp_sphdem.scene.loading import load_scene

GOOD = textwrap.dedent("""
    [scene]
    name = "t"
    metrics = ["free_fall"]
    [domain]
    lo = [-1.0, -1.0, -1.0]
    hi = [1.0, 1.0, 1.0]
    walls = []
    [time]
    end = 0.01
    output_interval = 0.005
    dt = 0.001
    [[regions]]
    phase = "soil"
    shape = "box"
    lo = [0.0, 0.0, 0.0]
    hi = [0.1, 0.1, 0.1]
    spacing = 0.05
    [presets.ci]
    time.end = 0.01
""")


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


# (description, file text or None for GOOD, extra CLI args, text expected in the message)
CASES = [
    ("unknown table", GOOD + "\n[scen]\nname = 'x'\n", [], "did you mean 'scene'"),
    ("unknown key with hint", GOOD + "\n[soil]\nfrction = 0.3\n", [], "soil.frction"),
    ("wrong type", GOOD + "\n[soil]\ndensity = \"heavy\"\n", [], "soil.density"),
    ("out of range", GOOD + "\n[soil]\nrestitution = 1.5\n", [], "soil.restitution"),
    ("negative length", GOOD + "\n[soil]\ndiameter = -0.003\n", [], "soil.diameter"),
    ("bad choice", _edit(GOOD, 'phase = "soil"', 'phase = "sand"'), [], "regions[0].phase"),
    ("inverted box", _edit(GOOD, "hi = [1.0, 1.0, 1.0]", "hi = [1.0, -2.0, 1.0]"), [], "domain.hi[1]"),
    ("bad TOML", GOOD + "\n[soil\n", [], "not valid TOML"),
    ("wrong list length", _edit(GOOD, "lo = [-1.0, -1.0, -1.0]", "lo = [-1.0, -1.0]"), [], "domain.lo"),
    ("module dependency", GOOD + "\n[modules]\ncohesion = true\n", [], "modules.cohesion"),
    ("water without sph", _edit(GOOD, 'phase = "soil"', 'phase = "water"'), [], "regions[0].phase"),
    ("outlet off the floor", GOOD + "\n[domain.outlet]\nshape = 'rect'\ncenter = [0.9, 0.0]\nsize = [0.5, 0.1]\n",
     [], "domain.outlet"),
    ("bool expected", GOOD + "\n[modules]\ndem = 1\n", [], "modules.dem"),
    ("integer expected", GOOD + "\n[soil]\ncontact_capacity = 2.5\n", [], "soil.contact_capacity"),
    ("not finite", GOOD + "\n[soil]\nfriction = nan\n", [], "soil.friction"),
    ("scaled kappa too large", None, ["--set", "soil.kappa_reference_diameter=1e-7"], "soil.kappa_reference_diameter"),
    ("unknown metric", _edit(GOOD, 'metrics = ["free_fall"]', 'metrics = ["nope"]'), [], "scene.metrics"),
    ("zero output interval", _edit(GOOD, "output_interval = 0.005", "output_interval = 0.0"), [],
     "time.output_interval"),
    ("--set out of range", None, ["--set", "time.end=-1"], "time.end"),
    ("--set unknown key", None, ["--set", "soil.stiffnes=10"], "did you mean 'stiffness'"),
    ("--set malformed", None, ["--set", "soil.stiffness"], "--set"),
    ("unknown preset", None, ["--resolution", "ultra"], "--resolution"),
    ("unavailable device", None, ["--device", "cuda:7"], "--device"),
    ("bad end time", None, ["--end-time", "soon"], "--end-time"),
]


def _run(tmp_path, capsys, text, args, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene = tmp_path / "scene.toml"
    scene.write_text(GOOD if text is None else text)
    out = tmp_path / "out"
    try:
        code = main(["run", str(scene), "--device", "cpu", "--out", str(out), "--quiet", *args])
    except SystemExit as e:  # argparse errors
        code = e.code
    err = capsys.readouterr().err
    return code, err, out


@pytest.mark.parametrize("desc,text,args,expect", CASES, ids=[c[0] for c in CASES])
def test_bad_input_exit_2(tmp_path, capsys, monkeypatch, desc, text, args, expect):
    code, err, out = _run(tmp_path, capsys, text, args, monkeypatch)
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("Warp CUDA warning")]
    assert len(lines) == 1, err
    assert expect in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()
    assert not (tmp_path / "runs").exists()


def test_catalogue_is_large_and_distinct():
    assert len(CASES) >= 15
    assert len({c[0] for c in CASES}) == len(CASES)


def test_missing_scene_file(tmp_path, capsys):
    code = main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"), "--quiet"])
    assert code == 2
    assert "file not found" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_unknown_builtin_scene_suggests(capsys):
    assert main(["run", "fre-fall", "--quiet"]) == 2
    assert "did you mean 'free-fall'" in capsys.readouterr().err


def test_good_scene_loads_and_good_override_applies():
    ls = load_scene("free-fall", resolution="ci", overrides=["time.end=0.1", "soil.friction=0.3"])
    assert ls.scene.time.end == 0.1 and ls.scene.soil.friction == 0.3 and ls.scene.preset == "ci"


def test_auto_resolution_picks_by_device():
    assert load_scene("free-fall", gpu=False).scene.preset == "coarse"
    assert load_scene("free-fall", gpu=True).scene.preset == "coarse"  # no seed preset: the next one
    with pytest.raises(SceneError):
        load_scene("free-fall", resolution="seed")


def test_override_parsing_and_merge():
    assert parse_override("a.b=3") == {"a": {"b": 3}}
    assert parse_override("a=[1, 2]") == {"a": [1, 2]}
    assert parse_override("a=word") == {"a": "word"}
    assert deep_merge({"a": {"b": 1, "c": 2}}, {"a": {"b": 5}}) == {"a": {"b": 5, "c": 2}}


def test_a_source_checkout_finds_its_built_in_scenes():
    """Run from the source tree without installing, the scenes are the checkout's scenes/ folder."""
    from warp_sphdem.scene.loading import SOURCE_SCENE_DIR, builtin_scene_names

    if not (SOURCE_SCENE_DIR.parent / "pyproject.toml").is_file():
        pytest.skip("the package under test is installed, not a source checkout")
    assert (SOURCE_SCENE_DIR / "ground-collapse.toml").is_file()
    assert sorted(p.stem for p in SOURCE_SCENE_DIR.glob("*.toml")) == builtin_scene_names()


def test_build_numbers_particles_in_cell_order_and_each_keeps_its_region():
    """Slots in cell order (z slowest, x fastest); ``id`` the place in the regions' order; every attribute
    travels with its particle: the first region (fixed, on top, moving) holds ids 0..k-1."""
    import numpy as np

    from warp_sphdem.scene.builder import build_phase, cell_order
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene

    d = 0.01
    data = {"scene": {"name": "order"}, "modules": {"dem": True},
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [0.1, 0.05, 0.1]}, "soil": {"diameter": d},
            "time": {"end": 0.1, "output_interval": 0.1},
            "regions": [{"phase": "soil", "shape": "box", "lo": [0.0, 0.0, 0.06], "hi": [0.1, 0.05, 0.08],
                         "fixed": True, "velocity": [0.0, 0.0, -1.0]},
                        {"phase": "soil", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [0.1, 0.05, 0.03],
                         "jitter": 0.1}]}
    h = build_phase(from_dict(Scene, data, src="test"), "soil")
    x, ids, fixed, v = h["position"], h["id"], h["fixed"], h["velocity"]
    n = len(ids)
    assert sorted(ids.tolist()) == list(range(n))
    assert (cell_order(x, [0.0, 0.0, 0.0], d) == np.arange(n)).all()  # already in cell order
    top = fixed == 1
    assert 0 < top.sum() < n
    assert (x[top, 2] > 0.05).all() and (x[~top, 2] < 0.035).all()
    assert (v[top, 2] == -1.0).all() and (v[~top] == 0.0).all()
    assert sorted(ids[top].tolist()) == list(range(int(top.sum())))  # the first region's ids come first
    assert (ids[:int((~top).sum())] >= top.sum()).all()  # yet its grains sit above: later slots
    data["scene"]["numbering"] = "regions"
    g = build_phase(from_dict(Scene, data, src="test"), "soil")
    assert (g["id"] == np.arange(n)).all() and (g["fixed"][: int(top.sum())] == 1).all()
    assert (g["position"][ids] == x).all()  # the same particles, slot = id
