"""Run warnings: unconverged pressure solves and neighbour lists near their capacity are reported at the end of
a run and in summary.json's ``warnings`` (status unchanged), or stop it with time.stop_on_warning (exit 3);
a neighbour list that overflows during set-up (the dry pre-settle) stops the run cleanly with exit 3."""

import json

import h5py
import pytest

from warp_sphdem.cli import main
from warp_sphdem.run_watch import LIST_FILL_WARN, RunWatch


def run_cli(tmp_path, scene, *args, name="run"):
    out = tmp_path / name
    code = main(["run", scene, "--device", "cpu", "--quiet", "--resolution", "ci", "--out", str(out), *args])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return code, out, summary


def test_unconverged_ppe_is_a_warning_and_status_stays_completed(tmp_path, capsys):
    code, out, s = run_cli(tmp_path, "dam-break", "--end-time", "0.02", "--set", "water.ppe_max_iterations=1")
    assert code == 0 and s["status"] == "completed"
    st = s["solver_stats"]["water"]
    assert st["cg_unconverged_steps"] == st["ppe_steps"] == s["steps"]
    assert len(s["warnings"]) == 1
    w = s["warnings"][0]
    assert w.startswith("PPE:") and f"{st['ppe_steps']} of {st['ppe_steps']}" in w
    assert "water.ppe_max_iterations" in w
    assert f"warning: {w}" in capsys.readouterr().err
    assert (out / "checkpoint.h5").exists()
    # the same run with the default cap converges every solve and warns of nothing
    code, _, s0 = run_cli(tmp_path, "dam-break", "--end-time", "0.02", name="default")
    assert code == 0 and s0["solver_stats"]["water"]["cg_unconverged_steps"] == 0 and s0["warnings"] == []


def test_stop_on_warning_stops_at_the_first_frame_with_exit_3(tmp_path, capsys):
    code, out, s = run_cli(tmp_path, "dam-break", "--end-time", "0.02", "--set", "water.ppe_max_iterations=1",
                           "--set", "time.stop_on_warning=true")
    assert code == 3 and s["status"] == "stopped"
    assert s["message"].startswith("time.stop_on_warning: stopped at step") and "PPE:" in s["message"]
    # the first output frame after t = 0 is where the warning is first seen
    assert s["sim_time"] == pytest.approx(0.0025, rel=1e-9)
    err = capsys.readouterr().err
    assert "time.stop_on_warning" in err and "last_good.h5" in err
    with h5py.File(out / "last_good.h5", "r") as f:
        assert f.attrs["step"] == s["steps"]
    assert not (out / "checkpoint.h5").exists()


def test_water_list_near_capacity_warns(tmp_path):
    # the initial lattice puts 57 particles within the kernel radius: 57 of 62 entries is 92 %
    code, out, s = run_cli(tmp_path, "hydrostatic", "--end-time", "0.02", "--set", "water.neighbor_capacity=62")
    assert code == 0 and s["status"] == "completed"
    fill = s["list_fill_max"]["water.neighbor_capacity"]
    assert fill["capacity"] == 62 and 0.9 <= fill["fraction"] <= 1.0
    assert [w for w in s["warnings"] if w.startswith("water.neighbor_capacity:")]
    code, out, s = run_cli(tmp_path, "hydrostatic", "--end-time", "0.02", name="default")
    assert code == 0 and s["warnings"] == []
    assert s["list_fill_max"]["water.neighbor_capacity"]["longest"] == fill["longest"]


def test_list_fill_keeps_the_peak_of_every_build():
    """The near-capacity warning reads the longest list of any build from 90 % of the capacity up, not only
    the lists standing at a frame: a peak between two frames is still reported."""
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation
    from warp_sphdem.solvers.base import warn_count

    assert warn_count(62) == 56 and warn_count(10) == 9 and warn_count(1) == 1
    sc = load_scene("hydrostatic", resolution="ci", overrides=["water.neighbor_capacity=62"]).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    sim.advance(2)
    water = sim.solvers["water"]
    longest, cap = water.list_fill()
    assert cap == 62 and 56 <= longest <= 62
    water.nl.count.zero_()  # the lists as if they had shrunk since: the build's peak stays
    assert water.list_fill() == (longest, 62)
    sim.advance(1)
    assert water.list_fill()[0] >= longest


class _Lists:
    def __init__(self, n, cap):
        self.n, self.cap = n, cap

    def list_fill(self):
        return self.n, self.cap


class _Sim:
    def __init__(self, **solvers):
        self.solvers = solvers
        self.step_count, self.time = 10, 0.01


def test_list_fill_rule_is_ninety_percent_of_capacity():
    assert LIST_FILL_WARN == 0.9
    sim = _Sim(soil=_Lists(28, 32))  # 87.5 %
    w = RunWatch(sim)
    w.observe(sim)
    assert w.warnings() == []
    sim.solvers["soil"].n = 29  # 90.6 %
    w.observe(sim)
    assert len(w.warnings()) == 1 and w.warnings()[0].startswith("soil.contact_capacity: ")
    sim.solvers["soil"].n = 3  # the peak seen stays reported
    w.observe(sim)
    assert w.fill_report()["soil.contact_capacity"]["longest"] == 29


def test_dem_list_fill_reads_the_longest_list(tmp_path):
    code, out, s = run_cli(tmp_path, "ground-collapse-dry", "--end-time", "0.01")
    assert code == 0
    fill = s["list_fill_max"]["soil.contact_capacity"]
    assert fill["capacity"] == s["solver_stats"]["soil"]["contact_capacity"]
    # the end frame is among those sampled: the peak is at least the final longest list
    assert s["solver_stats"]["soil"]["neighbor_list_max"] <= fill["longest"] <= fill["capacity"]
    assert fill["longest"] > 0


def test_overflow_during_presettle_exits_3_and_writes_nothing(tmp_path, capsys):
    # four entries per grain overflow in the first list builds of the dry pre-settle
    code, out, s = run_cli(tmp_path, "ground-collapse", "--set", "soil.contact_capacity=4")
    assert code == 3 and s is None and not out.exists()
    err = capsys.readouterr().err
    assert "soil.contact_capacity: 4 neighbour-list entries overflowed" in err
    assert "during set-up" in err and "nothing written" in err
    assert "Traceback" not in err and "error:" not in err


def test_resumed_run_keeps_the_warnings_of_its_first_part(tmp_path):
    code, out, s = run_cli(tmp_path, "hydrostatic", "--end-time", "0.02", "--set", "water.neighbor_capacity=62",
                           "--set", "water.ppe_max_iterations=40")
    assert code == 0 and len(s["warnings"]) == 2
    code = main(["run", "--resume", str(out), "--device", "cpu", "--quiet", "--end-time", "0.03"])
    s2 = json.loads((out / "summary.json").read_text())
    assert code == 0 and s2["resumed"] == 1 and s2["sim_time"] == pytest.approx(0.03)
    # the list peak seen before the resume point is still reported, once; the PPE count covers the whole run
    assert [w for w in s2["warnings"] if w.startswith("water.neighbor_capacity:")]
    assert len(s2["warnings"]) == 2
    st, st2 = s["solver_stats"]["water"], s2["solver_stats"]["water"]
    assert st2["cg_unconverged_steps"] > st["cg_unconverged_steps"] > 0
    assert f"PPE: {st2['cg_unconverged_steps']} of {st2['ppe_steps']} " in s2["warnings"][0]
    assert s2["list_fill_max"]["water.neighbor_capacity"]["longest"] >= \
        s["list_fill_max"]["water.neighbor_capacity"]["longest"]
