"""Checkpoints and --resume: a run to 2T equals a run to T resumed to 2T, bit for bit on the CPU; a run
killed with SIGKILL while writing leaves a readable checkpoint and resumes from it to the same end state."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from warp_sphdem.io.checkpoint import load_checkpoint
from warp_sphdem.scene.config import load_toml
from warp_sphdem.solvers.dem import live_slots
from warp_sphdem.runner import RunOptions, run
from warp_sphdem.scene.loading import builtin_scene_path
from warp_sphdem.scene.tomlw import dumps


def _run(scene, out, end, *overrides, resume=None, usd=False, resolution="auto"):
    res = run(RunOptions(scene=scene, device="cpu", out=str(out), end_time=end, resolution=resolution,
                         overrides=tuple(overrides), quiet=True, resume=str(resume) if resume else None, usd=usd))
    assert res.exit_code == 0
    return res.out_dir


def _frames(path):
    with h5py.File(path, "r") as f:
        return [(int(g.attrs["step"]), {ph: {n: g[ph][n][()] for n in g[ph]} for ph in g})
                for g in (f["frames"][k] for k in sorted(f["frames"]))]


def _assert_same_state(a_dir, b_dir):
    a, aa = load_checkpoint(a_dir / "checkpoint.h5")
    b, ba = load_checkpoint(b_dir / "checkpoint.h5")
    assert aa["step"] == ba["step"] and aa["time"] == ba["time"]
    assert set(a) == set(b)
    live = _live_entries(a)
    np.testing.assert_array_equal(live, _live_entries(b), err_msg="contact counts")
    for k in a:
        x, y = a[k], b[k]
        if live is not None and k in ("solver/soil/contact_flag", "solver/soil/contact_xi"):
            # slots past a grain's count are free: whatever an earlier list left there is not state
            x, y = x.reshape(live.size, -1)[live], y.reshape(live.size, -1)[live]
        np.testing.assert_array_equal(x, y, err_msg=k)
    return a, aa


def _live_entries(state):
    cnt = state.get("solver/soil/contact_count")
    if cnt is None:
        return None
    return live_slots(cnt, len(state["solver/soil/contact_flag"]) // len(cnt)).reshape(-1)


def _assert_same_frames(a_dir, b_dir):
    fa, fb = _frames(a_dir / "frames.h5"), _frames(b_dir / "frames.h5")
    steps_b = [s for s, _ in fb]
    assert steps_b == sorted(set(steps_b)), "duplicate or unordered frames after resume"
    assert [s for s, _ in fa] == steps_b
    for (_, x), (_, y) in zip(fa, fb):
        for ph in x:
            for n in x[ph]:
                np.testing.assert_array_equal(x[ph][n], y[ph][n], err_msg=f"{ph}/{n}")


def test_free_fall_resume_identical(tmp_path):
    ck = "time.checkpoint_interval=0.05"
    a = _run("free-fall", tmp_path / "a", 0.2, ck)
    b = _run("free-fall", tmp_path / "b", 0.1, ck)
    assert load_checkpoint(b / "checkpoint.h5")[1]["step"] == 100
    _run(None, tmp_path / "b", 0.2, resume=b)
    _assert_same_state(a, b)
    _assert_same_frames(a, b)


def test_presettled_coupled_resume_identical_without_settling_again(tmp_path, monkeypatch):
    """ground-collapse at ci (dry pre-settle, then the water laid into the settled pores, coupled): the resumed
    run takes the settled bed and the fitted pore-water masses from the checkpoint instead of settling
    again, and ends bit for bit where the uninterrupted run does."""
    from warp_sphdem.simulation import Simulation

    ck = "time.checkpoint_interval=0.02"
    a = _run("ground-collapse", tmp_path / "a", 0.04, ck, resolution="ci")
    b = _run("ground-collapse", tmp_path / "b", 0.02, ck, resolution="ci")
    settles = []
    real = Simulation._settle

    def counted(self, *args):
        settles.append(args)
        return real(self, *args)

    monkeypatch.setattr(Simulation, "_settle", counted)
    _run(None, tmp_path / "b", 0.04, resume=b)
    assert settles == []
    _assert_same_state(a, b)
    _assert_same_frames(a, b)
    _assert_same_metrics(a, b)


def test_supplied_coupled_resume_identical(tmp_path):
    """With the groundwater supply (water.supply) on: the supply's pass counts travel with the checkpoint,
    so state, frames and the supplied and discharged water of a resumed run equal an uninterrupted run's."""
    sup = ('water.supply.walls=["x-","x+"]', "water.supply.level=0.05", "time.checkpoint_interval=0.15",
           "time.output_interval=0.05")
    a = _run("ground-collapse", tmp_path / "a", 0.3, *sup, resolution="ci")
    b = _run("ground-collapse", tmp_path / "b", 0.15, *sup, resolution="ci")
    _run(None, tmp_path / "b", 0.3, resume=b)
    state, _ = _assert_same_state(a, b)
    assert state["water/supply_count"].sum() > 0  # the supply ran after the resume point
    _assert_same_frames(a, b)
    _assert_same_metrics(a, b)


def test_box_supplied_resume_identical(tmp_path):
    """The rising groundwater with the outlet shut (water.supply.region = "box", close_outlet), resumed from
    a checkpoint inside an on-window: the gate restores the shut outlet, so the resumed run equals the
    uninterrupted one."""
    sup = ("water.supply.region=box", "water.supply.level=0.07", "water.supply.rise=0.4", "water.supply.start=0.1",
           "water.supply.duration=0.15", "water.supply.period=0.3", "water.supply.close_outlet=true",
           "water.supply.reserve=2e-4", "time.checkpoint_interval=0.15", "time.output_interval=0.05")
    a = _run("ground-collapse", tmp_path / "a", 0.3, *sup, resolution="ci")
    b = _run("ground-collapse", tmp_path / "b", 0.15, *sup, resolution="ci")
    _run(None, tmp_path / "b", 0.3, resume=b)
    state, _ = _assert_same_state(a, b)
    assert state["water/supply_count"].sum() > 0
    _assert_same_frames(a, b)
    _assert_same_metrics(a, b)


def _assert_same_metrics(a_dir, b_dir):
    """The resumed run's summary equals the uninterrupted one's: the metrics of the frames written before the
    resume are replayed from frames.h5, so a plugin must read each frame's fields, not the live state."""
    ma = json.loads((a_dir / "summary.json").read_text())["metrics"]
    mb = json.loads((b_dir / "summary.json").read_text())["metrics"]
    assert set(ma) == set(mb)
    for k in ma:
        assert ma[k] == mb[k], k


def test_permeameter_resume_replays_metrics_from_frames(tmp_path):
    """The permeameter's head curve and the settling sphere's porosity come from frame fields, so the metrics
    of a resumed run equal an uninterrupted run's."""
    ck = "time.checkpoint_interval=0.02"
    for scene in ("permeameter", "settling-sphere"):
        a = _run(scene, tmp_path / f"{scene}-a", 0.06, ck, "time.output_interval=0.02", resolution="ci")
        b = _run(scene, tmp_path / f"{scene}-b", 0.04, ck, "time.output_interval=0.02", resolution="ci")
        _run(None, b, 0.06, resume=b)
        _assert_same_metrics(a, b)


def test_bounce_resume_mid_contact_identical(tmp_path):
    src = builtin_scene_path("bounce")
    if not Path(src).exists():
        pytest.skip("scenes/bounce.toml (DEM) not there yet")
    raw = load_toml(src)
    floor = raw["domain"]["lo"][2]
    r = 0.5 * raw.get("soil", {}).get("diameter", 0.003)
    raw["regions"][0]["points"] = [[0.0, 0.0, floor + r + 0.001]]  # a 1 mm drop keeps the test short
    raw.pop("presets", None)
    raw["time"]["output_interval"] = 0.0005
    scene = tmp_path / "bounce-short.toml"
    scene.write_text(dumps(raw))
    t_hit = (2 * 0.001 / 9.81) ** 0.5
    t1, t2 = t_hit + 2.5e-4, t_hit + 1.5e-3  # t1 inside the ~0.6 ms contact, t2 after the rebound
    a = _run(str(scene), tmp_path / "a", t2, "time.checkpoint_interval=0.01")
    b = _run(str(scene), tmp_path / "b", t1, "time.checkpoint_interval=0.01")
    mid, _ = load_checkpoint(b / "checkpoint.h5")
    assert mid["soil/x"][0, 2] < floor + r, "checkpoint should fall inside the contact"
    _run(None, tmp_path / "b", t2, resume=b)
    end, _ = _assert_same_state(a, b)
    assert end["soil/v"][0, 2] > 0.0  # rebounded


def test_resume_drops_late_frames_and_rebuilds_damaged_usd(tmp_path, capsys):
    import shutil

    from pxr import Usd, UsdGeom

    ck = "time.checkpoint_interval=0.1"
    a = _run("free-fall", tmp_path / "a", 0.2, ck, usd=True)
    b = _run("free-fall", tmp_path / "b", 0.1, ck, usd=True)
    shutil.copy(b / "checkpoint.h5", tmp_path / "ck-0.1.h5")
    _run(None, b, 0.2, resume=b, usd=True)
    # as if killed at t = 0.2 s before its checkpoint, while saving the stage
    shutil.copy(tmp_path / "ck-0.1.h5", b / "checkpoint.h5")
    usd = b / "scene.usdc"
    usd.write_bytes(usd.read_bytes()[: usd.stat().st_size // 2])
    capsys.readouterr()
    res = run(RunOptions(scene=None, device="cpu", end_time=0.2, quiet=False, resume=str(b), usd=True))
    assert res.exit_code == 0
    assert "dropped 2 frame(s)" in capsys.readouterr().out
    _assert_same_state(a, b)
    _assert_same_frames(a, b)
    assert (b / "scene.usdc.damaged").exists()
    sa, sb = Usd.Stage.Open(str(a / "scene.usdc")), Usd.Stage.Open(str(b / "scene.usdc"))
    pa = UsdGeom.Points(sa.GetPrimAtPath("/World/soil")).GetPointsAttr()
    pb = UsdGeom.Points(sb.GetPrimAtPath("/World/soil")).GetPointsAttr()
    assert pa.GetTimeSamples() == pb.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
    for t in pa.GetTimeSamples():
        np.testing.assert_array_equal(np.asarray(pa.Get(t)), np.asarray(pb.Get(t)))
    assert sb.GetEndTimeCode() == 4.0


SLOW_SCENE = """
[scene]
name = "kill-test"
[modules]
gravity = true
[domain]
lo = [-1.0, -1.0, -50.0]
hi = [1.0, 1.0, 1.0]
walls = []
[time]
end = 1000.0
output_interval = 0.01
dt = 0.001
checkpoint_interval = 0.002
[[regions]]
phase = "soil"
shape = "box"
lo = [-0.05, -0.05, 0.0]
hi = [0.05, 0.05, 0.1]
spacing = 0.005
velocity = [0.1, 0.0, 1.0]
"""


def test_sigkill_mid_write_leaves_resumable_checkpoint(tmp_path):
    scene = tmp_path / "kill.toml"
    scene.write_text(SLOW_SCENE)
    out = tmp_path / "killed"
    ck, tmp = out / "checkpoint.h5", out / "checkpoint.h5.tmp"
    proc = subprocess.Popen([sys.executable, "-m", "warp_sphdem", "run", str(scene), "--device", "cpu", "--quiet",
                             "--usd", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    mid_write = False
    try:
        deadline = time.monotonic() + 60
        while not ck.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.005)
        assert ck.exists(), proc.stderr.read().decode() if proc.poll() is not None else "no checkpoint in 60 s"
        # wait for the next checkpoint to be half written, then kill without warning
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and proc.poll() is None:
            if tmp.exists():
                mid_write = True
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    arrays, attrs = load_checkpoint(ck)  # readable, complete
    assert attrs["step"] > 0 and arrays["soil/x"].shape == (8000, 3)
    t_ck = float(attrs["time"])
    end = round(t_ck + 0.025, 6)
    _run(None, out, end, resume=out, usd=True)
    ref = _run(str(scene), tmp_path / "ref", end, usd=True)
    _assert_same_state(ref, out)
    _assert_same_frames(ref, out)
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(out / "scene.usdc"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/soil")).GetPointsAttr()
    frames = _frames(out / "frames.h5")
    assert len(pts.GetTimeSamples()) == len(frames)
    np.testing.assert_array_equal(np.asarray(pts.Get(pts.GetTimeSamples()[-1])), frames[-1][1]["soil"]["position"])
    print(f"killed {'while writing' if mid_write else 'between'} checkpoints at t = {t_ck:g} s")


@pytest.mark.skipif(os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() == "FALSE",
                    reason="HDF5 file locking is switched off in this environment")
def test_resume_refuses_frames_locked_by_another_process(tmp_path):
    """A frames.h5 held open elsewhere (a viewer or a render while the run is resumed) is whole: the resume
    stops with exit 2 and leaves it in place instead of setting it aside as damaged (which would cost the
    resumed run its earlier frames)."""
    from warp_sphdem.io.checkpoint import prune_frames
    from warp_sphdem.scene.config import SceneError

    path = tmp_path / "frames.h5"
    with h5py.File(path, "w") as f:
        f.create_group("frames").create_group("000000").attrs["step"] = 0
    env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
    holder = subprocess.Popen([sys.executable, "-c", "import h5py, sys, time; f = h5py.File(sys.argv[1], 'r'); "
                               "print('open', flush=True); time.sleep(60)", str(path)], stdout=subprocess.PIPE,
                              env=env, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(SceneError, match="open in another process"):
            prune_frames(path, 0, log=lambda m: None)
        assert path.exists() and not (tmp_path / "frames.h5.damaged").exists()
    finally:
        holder.kill()
        holder.wait()


def test_finished_run_extends_with_resume(tmp_path, capsys):
    """Without time.checkpoint_interval a run still ends with checkpoint.h5 (time.final_checkpoint), so the
    CLI extends a finished run: to 0.04 s, then --resume to 0.08 s, ends on the last frame of one run to 0.08 s
    bit for bit."""
    from warp_sphdem.cli import main

    b = tmp_path / "b"
    assert main(["run", "bounce", "--device", "cpu", "--quiet", "--end-time", "0.04", "--out", str(b)]) == 0
    assert load_checkpoint(b / "checkpoint.h5")[1]["time"] == pytest.approx(0.04, rel=1e-12)
    assert main(["run", "--resume", str(b), "--device", "cpu", "--quiet", "--end-time", "0.08"]) == 0
    a = tmp_path / "a"
    assert main(["run", "bounce", "--device", "cpu", "--quiet", "--end-time", "0.08", "--out", str(a)]) == 0
    fa, fb = _frames(a / "frames.h5"), _frames(b / "frames.h5")
    assert fa[-1][0] == fb[-1][0] and len(fa) == len(fb)
    for n in fa[-1][1]["soil"]:
        np.testing.assert_array_equal(fa[-1][1]["soil"][n], fb[-1][1]["soil"][n], err_msg=n)
    assert fa[-1][1]["soil"]["velocity"][0, 2] != fa[len(fa) // 2][1]["soil"]["velocity"][0, 2]  # it moved
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert sb["resumed"] == 1 and sa["metrics"] == sb["metrics"]


def test_final_checkpoint_off_leaves_nothing_to_resume(tmp_path, capsys):
    from warp_sphdem.cli import main

    b = tmp_path / "b"
    assert main(["run", "free-fall", "--device", "cpu", "--quiet", "--resolution", "ci", "--end-time", "0.05",
                 "--set", "time.final_checkpoint=false", "--out", str(b)]) == 0
    assert (b / "summary.json").exists() and not (b / "checkpoint.h5").exists()
    capsys.readouterr()
    assert main(["run", "--resume", str(b), "--device", "cpu", "--quiet", "--end-time", "0.1"]) == 2
    assert "checkpoint.h5" in capsys.readouterr().err


def test_checkpoint_of_another_numbering_is_refused(tmp_path):
    """The state datasets are rows of slots: a checkpoint whose slots hold other particles than this build's
    (another numbering, or other radii) stops the resume with a SceneError (exit 2 on the command line)
    naming the attribute, and leaves the checkpoint as it was."""
    b = _run("free-fall", tmp_path / "b", 0.1, "time.checkpoint_interval=0.05")
    ck = b / "checkpoint.h5"
    with h5py.File(ck, "r+") as f:
        assert len(f.attrs["numbering/soil"]) == 16
        f.attrs["numbering/soil"] = "0" * 16
    before = ck.read_bytes()
    from warp_sphdem.scene.config import SceneError

    with pytest.raises(SceneError, match="numbering/soil"):
        run(RunOptions(scene=None, device="cpu", out=str(b), end_time=0.2, overrides=(), quiet=True,
                       resume=str(b)))
    assert ck.read_bytes() == before
