"""USD stage of a run: written live (`run --usd`) and by `export-usd` from frames.h5."""

import h5py
import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom  # noqa: E402

from warp_sphdem.cli import main  # noqa: E402
from warp_sphdem.runner import RunOptions, run  # noqa: E402
from warp_sphdem.io.usd import colormap

# ballistic column above a floor outlet in a closed box: the lower particles fall through and retire
HOPPER = """
[scene]
name = "hopper-ballistic"
[modules]
gravity = true
[domain]
lo = [0.0, 0.0, 0.0]
hi = [0.06, 0.02, 0.08]
walls = ["x-", "x+", "y-", "y+", "z-"]
outlet = { shape = "rect", center = [0.03, 0.01], size = [0.03, 0.02] }
[time]
end = 0.1
output_interval = 0.02
dt = 0.001
[[regions]]
phase = "soil"
shape = "box"
lo = [0.02, 0.006, 0.005]
hi = [0.04, 0.014, 0.07]
spacing = 0.004
"""


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("usd")
    (d / "hopper.toml").write_text(HOPPER)
    res = run(RunOptions(scene=str(d / "hopper.toml"), device="cpu", out=str(d / "run"), quiet=True, usd=True))
    assert res.exit_code == 0
    return res.out_dir


def _frames(run_dir):
    with h5py.File(run_dir / "frames.h5", "r") as f:
        return [(float(g.attrs["time"]), {n: g["soil"][n][()] for n in g["soil"]})
                for g in (f["frames"][k] for k in sorted(f["frames"]))]


def test_live_stage_matches_frames(hopper_run):
    frames = _frames(hopper_run)
    assert len(frames) == 6
    stage = Usd.Stage.Open(str(hopper_run / "scene.usdc"))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetTimeCodesPerSecond() == pytest.approx(50.0)  # 1 / output_interval
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == pytest.approx(5.0)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/soil"))
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert len(codes) == len(frames)
    retired_seen = False
    for code, (t, fr) in zip(codes, frames):
        assert code == pytest.approx(t * 50.0)
        act = fr["active"].astype(bool)
        retired_seen |= not act.all()
        np.testing.assert_array_equal(np.asarray(pts.GetPointsAttr().Get(code)), fr["position"][act])
        np.testing.assert_array_equal(np.asarray(pts.GetVelocitiesAttr().Get(code)), fr["velocity"][act])
        np.testing.assert_array_equal(np.asarray(pts.GetIdsAttr().Get(code)), fr["id"][act])
        np.testing.assert_allclose(np.asarray(pts.GetWidthsAttr().Get(code)), 2 * fr["radius"][act], rtol=1e-7)
        pv = UsdGeom.PrimvarsAPI(pts)
        vz = np.asarray(pv.GetPrimvar("vz").Get(code))
        np.testing.assert_array_equal(vz, fr["velocity"][act, 2])
        speed = np.asarray(pv.GetPrimvar("speed").Get(code))
        np.testing.assert_allclose(speed, np.linalg.norm(fr["velocity"][act], axis=1), rtol=1e-6)
        col = pts.GetDisplayColorPrimvar()
        assert col.GetInterpolation() == UsdGeom.Tokens.vertex
        rgb = np.asarray(col.Get(code))
        assert rgb.shape == (act.sum(), 3) and np.all((rgb >= 0) & (rgb <= 1))
        lo, hi = col.GetAttr().GetCustomData()["range"]
        np.testing.assert_allclose(rgb, colormap(fr["velocity"][act, 2], lo, hi, "coolwarm_r"), atol=1e-6)
    assert retired_seen, "the scene should retire particles through the outlet"
    # falling speeds up: the last frame's colours differ from the first's
    assert not np.allclose(np.asarray(pts.GetDisplayColorPrimvar().Get(codes[0]))[0],
                           np.asarray(pts.GetDisplayColorPrimvar().Get(codes[-1]))[0])


def test_walls_and_outlet_meshes(hopper_run):
    stage = Usd.Stage.Open(str(hopper_run / "scene.usdc"))
    for name in ("x_lo", "x_hi", "y_lo", "y_hi", "floor"):
        assert stage.GetPrimAtPath(f"/World/walls/{name}").IsA(UsdGeom.Mesh), name
    assert not stage.GetPrimAtPath("/World/walls/ceiling")
    floor = UsdGeom.Mesh(stage.GetPrimAtPath("/World/walls/floor"))
    # 4 quads around the outlet: their area is the floor's minus the opening's
    p = np.asarray(floor.GetPointsAttr().Get()).reshape(-1, 4, 3)
    area = sum((q[:, 0].max() - q[:, 0].min()) * (q[:, 1].max() - q[:, 1].min()) for q in p)
    assert len(p) <= 4 and area == pytest.approx(0.06 * 0.02 - 0.03 * 0.02, rel=1e-6)
    outlet = UsdGeom.Mesh(stage.GetPrimAtPath("/World/outlet"))
    q = np.asarray(outlet.GetPointsAttr().Get())
    np.testing.assert_allclose([q[:, 0].min(), q[:, 0].max(), q[:, 2].max()], [0.015, 0.045, 0.0], atol=1e-7)


def test_export_usd_stride_fields_ascii(hopper_run):
    frames = _frames(hopper_run)
    assert main(["export-usd", str(hopper_run), "--stride", "2", "--ascii", "--fields", "vz",
                 "--color-by", "speed"]) == 0
    path = hopper_run / "scene.usda"
    assert path.read_text().startswith("#usda")
    stage = Usd.Stage.Open(str(path))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/soil"))
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert len(codes) == 3
    for code, (t, fr) in zip(codes, frames[::2]):
        act = fr["active"].astype(bool)
        np.testing.assert_array_equal(np.asarray(pts.GetPointsAttr().Get(code)), fr["position"][act])
    pv = UsdGeom.PrimvarsAPI(pts)
    assert pv.HasPrimvar("vz") and not pv.HasPrimvar("speed")
    assert pts.GetDisplayColorPrimvar().GetAttr().GetCustomData()["field"] == "speed"
    # the default export rebuilds the binary stage identically to the live one
    live_stage = Usd.Stage.Open(str(hopper_run / "scene.usdc"))
    live = np.asarray(UsdGeom.Points(live_stage.GetPrimAtPath("/World/soil")).GetPointsAttr().Get(5.0))
    del live_stage
    assert main(["export-usd", str(hopper_run)]) == 0
    again = Usd.Stage.Open(str(hopper_run / "scene.usdc"))
    np.testing.assert_array_equal(np.asarray(UsdGeom.Points(again.GetPrimAtPath("/World/soil")).GetPointsAttr()
                                             .Get(5.0)), live)


def test_export_usd_bad_input(hopper_run, tmp_path, capsys):
    assert main(["export-usd", str(tmp_path)]) == 2
    assert main(["export-usd", str(hopper_run), "--stride", "0"]) == 2
    assert main(["export-usd", str(hopper_run), "--fields", "vz,bogus"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "allowed" in err


def test_colormap_ends():
    np.testing.assert_allclose(colormap([0.0, 1.0, 2.0], 0.0, 1.0, "viridis"),
                               [[0.267, 0.0049, 0.3294], [0.9932, 0.9062, 0.1439], [0.9932, 0.9062, 0.1439]],
                               atol=1e-6)
