"""Groundwater supply along side walls (water.supply, warp_sphdem/solvers/supply.py): water that left through the
outlet comes back in strips along the walls up to the supply level, on its schedule, and only where the
water has drained; a scene without it builds nothing of it."""

import numpy as np
import pytest
import warp as wp

from warp_sphdem.scene.config import SceneError

from warp_sphdem.scene.config import from_dict
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation
from warp_sphdem.solvers.supply import SITE_FREE_RADIUS

wp.config.quiet = True

D = 0.008  # m, water spacing of the small box
W = 0.08  # m, box width (x)


def _data(supply=None, end=0.3):
    water = {"spacing": D, "ppe_tolerance": 1e-4}
    if supply is not None:
        water["supply"] = supply
    return {
        "scene": {"name": "supply"},
        "modules": {"sph": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [W, 0.04, 0.08], "walls": ["x-", "x+", "y-", "y+", "z-"],
                   "outlet": {"shape": "rect", "center": [0.04, 0.02], "size": [0.016, 0.04]}},
        "water": water,
        "time": {"end": end, "output_interval": 0.01},
        "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [W, 0.04, 0.04]}],
    }


def _sim(supply=None):
    return Simulation(from_dict(Scene, _data(supply), src="test"), "cpu", log=lambda m: None)


def _ci(extra=(), device="cpu"):
    """The coupled ground-collapse box at ci (560 grains of 10 mm, 400 water particles)."""
    from warp_sphdem.scene.loading import load_scene

    return Simulation(load_scene("ground-collapse", resolution="ci", overrides=list(extra)).scene, device,
                      log=lambda m: None)


SUPPLY = {"walls": ["x-", "x+"], "level": 0.04}
CI_SUPPLY = ['water.supply.walls=["x-","x+"]', "water.supply.level=0.05"]
CI_RAISED = ['water.supply.walls=["x-","x+"]', "water.supply.level=0.06", "water.supply.reserve=1e-4"]


def test_supply_runs_only_on_its_schedule():
    sim = _ci(CI_SUPPLY + ["water.supply.start=0.1", "water.supply.period=0.15", "water.supply.duration=0.05"])
    prm = sim.supply.prm
    on_rises = off_rises = 0
    last = 0
    while sim.time < 0.5 - 1e-9:
        sim.step()
        now = int(sim.water.fields["supply_count"].numpy().sum())
        t = sim.step_count * sim.dt
        on = t >= prm.start and (t - prm.start) % prm.period < prm.duration
        if now > last:
            on_rises += on
            off_rises += not on
        last = now
    assert on_rises > 0
    assert off_rises == 0


def test_a_scene_without_supply_builds_none():
    sim = _sim()
    assert sim.supply is None
    assert "supply_count" not in sim.water.fields


@pytest.mark.parametrize("supply, key", [
    ({"walls": ["x-"]}, "water.supply.level"),
    ({"walls": ["x-"], "level": 0.2}, "water.supply.level"),
    ({"walls": ["x-"], "level": 0.04, "width": 0.05}, "water.supply.width"),
    ({"walls": ["x-"], "level": 0.04, "period": 0.1}, "water.supply.duration"),
    ({"walls": ["x-"], "level": 0.04, "period": 0.1, "duration": 0.2}, "water.supply.duration"),
    ({"walls": ["z-"], "level": 0.04}, "water.supply.walls"),
    ({"level": 0.04, "reserve": 1e-4}, "water.supply.walls"),
])
def test_bad_supply_names_its_key(supply, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        from_dict(Scene, _data(supply), src="test")


def test_open_wall_cannot_supply():
    data = _data({"walls": ["y-"], "level": 0.04})
    data["domain"]["walls"] = ["x-", "x+", "y+", "z-"]
    with pytest.raises(SceneError, match=r"water\.supply\.walls: 'y-' is not a solid wall"):
        from_dict(Scene, data, src="test")


def test_supply_refills_the_drained_strips_and_keeps_the_books():
    """The coupled ci box with and without the supply, step by step: the metric's discharged and supplied
    water equal the mass of the particles retired at each step (their ``retired_step``) and of those active
    again after it; a particle
    comes back only on a dry site (no other water within half a spacing); the water at the walls and the
    water table away from the opening stay higher than without the supply."""
    from warp_sphdem.metrics.coupled import GroundCollapse

    out = {}
    for name, extra in (("held", CI_SUPPLY), ("free", []), ("raised", CI_RAISED)):
        sim = _ci(extra)
        gc = GroundCollapse(sim)
        gc.frame(sim, sim.frame_fields(sorted(GroundCollapse.needs)))  # t = 0: the reserve is not outflow
        n = sim.water.count
        mass = sim.water.mass.numpy()[:n].astype(np.float64)
        left = came = 0.0
        nearest = []
        was = sim.water.active.numpy()[:n] != 0
        while sim.time < 0.5 - 1e-9:
            sim.step()
            now = sim.water.active.numpy()[:n] != 0
            # retired this step (the guard records the step), whether or not it came back in the same step
            gone = sim.water.fields["retired_step"].numpy()[:n] == sim.step_count
            left += mass[gone].sum()
            new = now & (~was | gone)
            came += mass[new].sum()
            if new.any():
                x = sim.water.x.numpy()[:n].astype(np.float64)
                d = np.linalg.norm(x[new][:, None, :] - x[now & ~new][None, :, :], axis=-1)
                nearest.append(d.min())
            was = now
        gc.frame(sim, sim.frame_fields(sorted(GroundCollapse.needs)))
        m = gc.result(sim)
        assert m["discharged_water_kg"][0][1] == 0.0
        assert m["discharged_water_kg"][-1][1] == pytest.approx(left, rel=1e-6)
        in_box = float(mass[now].sum())
        supplied = m["supplied_water_kg"][-1][1] if "supplied_water_kg" in m else 0.0
        assert in_box == pytest.approx(m["initial_water_kg"] + supplied - m["discharged_water_kg"][-1][1], rel=1e-5)
        x = sim.water.x.numpy()[:n][now]
        strip = x[(x[:, 0] < 0.025) | (x[:, 0] > 0.275)]
        out[name] = (m["water_table_m"][-1][1], float(np.percentile(strip[:, 2], 90)), m)
        if name != "free":
            assert came > 0.01
            assert m["supplied_water_kg"][-1][1] == pytest.approx(came, rel=1e-6)
            # placed where no water stood within SITE_FREE_RADIUS spacings at the step's start; the others
            # move by a fraction of that in one step
            assert min(nearest) > 0.7 * SITE_FREE_RADIUS * sim.supply.spacing
        else:
            assert "supplied_water_kg" not in m and came == 0.0 and sim.supply is None
    assert out["held"][0] > out["free"][0] + 0.005
    assert out["held"][1] > out["free"][1] + 0.005
    # with a reserve the water table rises above its initial 43.7 mm towards the 60 mm level
    m = out["raised"][2]
    assert m["reserve_water_kg"] > 0.1 and m["initial_water_kg"] == pytest.approx(out["free"][2]["initial_water_kg"])
    assert out["raised"][0] > m["water_table_m"][0][1] + 0.005


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs a GPU")
def test_supply_in_a_captured_cuda_graph_matches_eager_steps():
    """On CUDA the step, supply included, is replayed as a CUDA graph (Simulation.advance): the same
    placements as the same steps launched one by one (device-side pool and counters, no host read)."""
    counts = []
    for graph in (True, False):
        sim = _ci(CI_SUPPLY + [f"time.cuda_graph={str(graph).lower()}"], device="cuda:0")
        sim.advance(60)
        counts.append(int(sim.water.fields["supply_count"].numpy().sum()))
        assert sim.use_graph == graph
    assert counts[0] > 0
    # atomics order the pool differently from run to run on a GPU: the count, not the particles, must agree
    assert abs(counts[0] - counts[1]) <= max(2, 0.1 * counts[1])


# the rising and falling groundwater of region = "box": on from 0.1 s for 0.15 s of every 0.3 s, climbing
# at 0.4 m/s to 70 mm (60 mm by the window's end), the outlet shut while on
CI_BOX = ["water.supply.region=box", "water.supply.level=0.07", "water.supply.rise=0.4", "water.supply.start=0.1",
          "water.supply.period=0.3", "water.supply.duration=0.15", "water.supply.close_outlet=true",
          "water.supply.reserve=2e-4"]


def test_box_supply_raises_the_table_from_below_with_the_outlet_shut():
    """region = "box": in each on-window the outlet is shut and nothing leaves (but what the closing floor
    would cut, in the step it shuts); placements stay under the climbing level; the water table reaches the
    window's level; the refilled water is as dense as the saturated bed, not denser; between windows the
    outlet is open again and the water drains."""
    from warp_sphdem.kernels.guard import OUTLET_CLOSING
    from warp_sphdem.metrics.coupled import GroundCollapse

    sim = _ci(CI_BOX)
    su = sim.supply
    prm = su.prm
    assert su.prm.colours == 8 and su.prm.eps_from_soil == 1
    n = sim.water.count
    lo = float(sim.scene.domain.lo[2])
    gc = GroundCollapse(sim)
    was = sim.water.active.numpy()[:n] != 0
    table_at_window_end = None
    shut_seen = open_after = 0
    retired_in_window = 0
    while sim.time < 0.4 - 1e-9:
        sim.step()
        t = sim.step_count * sim.dt
        on = su.on(t)
        gate = int(sim.outlet_open.numpy()[0])
        first = on and not su.on(t - sim.dt)
        if on:
            assert gate == (int(OUTLET_CLOSING) if first else 0)
            shut_seen += 1
            retired = sim.soil.fields["retired_step"].numpy() == sim.step_count
            gone_w = sim.water.fields["retired_step"].numpy()[:n] == sim.step_count
            if not first:
                retired_in_window += int(retired.sum() + gone_w.sum())
        else:
            assert gate == 1
            open_after += t > prm.start
        now = sim.water.active.numpy()[:n] != 0
        new = now & ~was
        if new.any():
            z = sim.water.x.numpy()[:n][new][:, 2]
            level = min(prm.level, prm.rise * (t - (prm.start + np.floor((t - prm.start) / prm.period) * prm.period)))
            assert z.max() <= lo + level + 1e-6
        was = now
        if table_at_window_end is None and t >= prm.start + prm.duration - 0.5 * sim.dt:
            fields = sim.frame_fields(sorted(GroundCollapse.needs))
            gc.frame(sim, fields)
            table_at_window_end = gc.result(sim)["water_table_m"][-1][1]
            rho = sim.water.fields["density"].numpy()[:n][now]
            eps = sim.water.fields["porosity"].numpy()[:n][now]
            ratio = rho / (eps * sim.scene.water.density)
            # the closed box's own bed at 0.25 s: median 1.03, 90th percentile 1.15 (ci's 10 mm grains)
            assert np.median(ratio) < 1.1 and np.percentile(ratio, 90) < 1.3
    assert shut_seen > 0 and open_after > 0
    assert retired_in_window == 0
    # the window's level: 0.4 m/s x 0.15 s = 60 mm, against the 43.7 mm table at the start
    assert table_at_window_end > 0.06 - sim.scene.water.spacing
    assert su.on(0.2) and not su.on(0.3)


def test_the_closing_step_retires_what_the_floor_would_cut():
    """guard.retire_and_check with the outlet shutting (OUTLET_CLOSING): a particle over the opening whose
    centre is within its radius of the floor plane leaves; one higher up, one beside the opening on the
    solid floor, and all of them once the outlet is shut (0), stay."""
    from warp_sphdem.kernels import guard

    b = guard.Boundary()
    b.lo, b.hi = wp.vec3(0.0, 0.0, 0.0), wp.vec3(0.3, 0.05, 0.2)
    b.open_faces = 0
    b.outlet = 1
    b.outlet_lo, b.outlet_hi = wp.vec2(0.105, 0.0), wp.vec2(0.195, 0.05)
    b.margin = 0.006
    r = 0.0015
    x = np.array([[0.15, 0.025, 0.0009],  # over the opening, cut by the floor plane: leaves
                  [0.15, 0.025, 0.0030],  # over the opening, clear of the plane: stays
                  [0.10, 0.025, 0.0012]],  # beside the opening, resting on the floor: stays
                 np.float32)
    for state, expect in ((int(guard.OUTLET_CLOSING), [0, 1, 1]), (0, [1, 1, 1])):
        flag = wp.array([state], dtype=wp.int32, device="cpu")
        b.outlet_open = flag
        active = wp.ones(3, dtype=wp.int32, device="cpu")
        retired = wp.zeros(3, dtype=wp.int32, device="cpu")
        status = wp.zeros(guard.GUARD_STATUS_SIZE, dtype=wp.int32, device="cpu")
        wp.launch(guard.retire_and_check, dim=3,
                  inputs=[b, wp.array(x, dtype=wp.vec3, device="cpu"), wp.zeros(3, dtype=wp.vec3, device="cpu"),
                          wp.full(3, r, dtype=float, device="cpu"), active, retired,
                          wp.array([7], dtype=wp.int32, device="cpu"), 10.0, status, 0], device="cpu")
        assert active.numpy().tolist() == expect


@pytest.mark.parametrize("supply, key", [
    ({"region": "box", "walls": ["x-"], "level": 0.04}, "water.supply.walls"),
    ({"region": "box"}, "water.supply.level"),
    ({"rise": 0.1}, "water.supply.walls"),
    ({"close_outlet": True}, "water.supply.walls"),
])
def test_bad_box_supply_names_its_key(supply, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        from_dict(Scene, _data(supply), src="test")


def test_close_outlet_needs_an_outlet():
    data = _data({"region": "box", "level": 0.04, "close_outlet": True})
    data["domain"].pop("outlet")
    with pytest.raises(SceneError, match=r"water\.supply\.close_outlet"):
        from_dict(Scene, data, src="test")


def _soil_out_series(extra, end):
    from warp_sphdem.metrics.coupled import GroundCollapse

    sim = _ci(extra)
    gc = GroundCollapse(sim)
    while sim.time < end - 1e-9:
        sim.step()
        if sim.step_count % 5 == 0:
            gc.frame(sim, sim.frame_fields(sorted(GroundCollapse.needs)))
    m = gc.result(sim)
    t, soil = np.array(m["discharged_soil_kg"]).T
    return sim, lambda a, b: float(np.interp(b, t, soil) - np.interp(a, t, soil))


def test_cycled_groundwater_discharges_soil_in_every_drain_window():
    """The ci box with its groundwater raised from below and let drain again (on 0.3-0.65 s of every 0.6 s,
    the outlet shut meanwhile): soil leaves in each drain window, the second included, and none while the
    outlet is shut; in the closed box the discharge has stopped by then (ci: 0.24 vs 0.30 kg by 0.3 s, then
    0.11 and 0.05 kg in the two drain windows against 0.001 kg)."""
    cyc = ["water.supply.region=box", "water.supply.level=0.1", "water.supply.rise=0.2", "water.supply.start=0.3",
           "water.supply.period=0.6", "water.supply.duration=0.35", "water.supply.close_outlet=true",
           "water.supply.reserve=1e-3", "water.neighbor_capacity=128"]
    sim, out = _soil_out_series(cyc, 1.5)
    assert sim.supply.on(0.5) and not sim.supply.on(0.7)
    assert out(0.31, 0.64) == 0.0 and out(0.91, 1.24) == 0.0  # shut (frames every 5 steps of 4 ms)
    first, second = out(0.65, 0.9), out(1.25, 1.5)
    _, closed = _soil_out_series([], 1.5)
    assert closed(0.65, 1.5) < 0.01
    assert first > 0.02 and second > 0.02
