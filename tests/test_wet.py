"""Wet soil in the DEM solver (paper section 3.6, eq. 29): the liquid-bridge life cycle per pair, the force
against the host model ``warp_sphdem.solvers.cohesion.bridge_force``, saturation scaling, a hanging grain, the
bridge state across a checkpoint, and the wet scenes at their ci preset. CPU device, a few particles.
"""

import json
import math

import numpy as np
import pytest

from warp_sphdem.solvers import cohesion
from warp_sphdem.scene.config import from_dict
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation

D = 0.003
R = 0.5 * D
RHO = 2600.0
M = RHO * math.pi / 6.0 * D ** 3
GAMMA = 0.0728


def make(regions, *, soil=None, gravity=(0.0, 0.0, 0.0), walls=(), cohesion_on=True):
    data = {
        "scene": {"name": "test-wet"},
        "modules": {"gravity": True, "dem": True, "cohesion": cohesion_on},
        "domain": {"lo": [-0.05, -0.05, 0.0], "hi": [0.05, 0.05, 0.05], "gravity": list(gravity),
                   "walls": list(walls)},
        "soil": {"diameter": D, "stiffness": 1000.0, "kappa": 15.0, "water_content": 0.08, **(soil or {})},
        "time": {"end": 1.0, "output_interval": 1.0},
        "regions": regions,
    }
    return Simulation(from_dict(Scene, data, src="test"), "cpu", log=lambda m: None)


def points(pts, **kw):
    return {"phase": "soil", "shape": "points", "points": np.asarray(pts, dtype=float).tolist(), **kw}


def pair_at(sim, gap, d=D):
    """Put the two grains (diameter ``d``) at surface gap ``gap`` (m) on the x axis, at rest."""
    h = 0.5 * (d + gap)
    sim.soil.x.assign(np.array([[-h, 0.0, 0.02], [h, 0.0, 0.02]], np.float32))
    sim.soil.v.zero_()
    sim.solvers["soil"].omega.zero_()


def pair_force(sim, gap, d=D):
    """Force on grain 0 (N) for one step taken at ``gap``; positions are re-placed by the caller."""
    pair_at(sim, gap, d)
    sim.step()
    f = sim.solvers["soil"].force.numpy()[:2].astype(np.float64)
    assert np.array_equal(f[0], -f[1])  # action equals reaction bitwise
    return f[0]


def host_volume(w, n=1):
    return float(cohesion.bridge_volume(w, R, R, RHO, 1000.0, n, n))


@pytest.mark.parametrize("w,theta", [(0.08, 0.0), (0.02, 0.4), (1.0, 0.0)])
def test_bridge_life_cycle_matches_host_model(w, theta):
    """Touch, separate: the force is kappa * bridge_force along +x up to the rupture distance, then 0; after
    rupture a gap below s_c feels nothing until the grains touch again."""
    kappa = 15.0
    sim = make([points([[-R, 0, 0.02], [R, 0, 0.02]])], soil={"water_content": w, "contact_angle": theta})
    dem = sim.solvers["soil"]
    V = host_volume(w)  # two grains, one bridge each
    sc = float(cohesion.rupture_distance(V, theta))
    assert dem.cell_size >= 2 * R + sc  # the grid sees every pair that can hold a bridge
    assert pair_force(sim, -1e-6)[0] > 0.0  # touch: the bridge forms (and pulls, overlap is tiny)
    for frac in (0.0, 0.1, 0.4, 0.8, 0.99):
        gap = frac * sc
        f = pair_force(sim, gap)
        ref = float(cohesion.bridge_force(R, R, gap, V, theta, GAMMA, kappa))
        assert ref > 0.0
        assert f[0] == pytest.approx(ref, rel=1e-5, abs=1e-12)
        assert f[1] == 0.0 and f[2] == 0.0
        assert dem.nbridge[dem.cur].numpy()[:2].tolist() == [1, 1]
    assert np.all(pair_force(sim, 1.02 * sc) == 0.0)  # ruptured
    assert dem.nbridge[dem.cur].numpy()[:2].tolist() == [0, 0]
    assert np.all(pair_force(sim, 0.5 * sc) == 0.0)  # back within s_c, but no bridge any more
    assert pair_force(sim, -1e-7)[0] > 0.0  # touching again forms a new bridge
    f = pair_force(sim, 0.5 * sc)
    assert f[0] == pytest.approx(float(cohesion.bridge_force(R, R, 0.5 * sc, V, theta, GAMMA, kappa)), rel=1e-5)


@pytest.mark.parametrize("ref_d,expect", [(0.0, 2.0), (D, 4.0)])
def test_kappa_reference_diameter_keeps_bridge_force_per_area(ref_d, expect):
    """Grains twice as large, same water content and relative gap: the toroid is self-similar, so the bridge
    force doubles at a fixed kappa; with ``soil.kappa_reference_diameter`` (kappa 15 at 3 mm) kappa doubles
    as well and the force per grain cross-section F / d^2, which sets Rumpf's tensile strength, is kept."""

    def bridged_force(d):
        sim = make([points([[-d, 0, 0.02], [d, 0, 0.02]])],
                   soil={"diameter": d, "kappa_reference_diameter": ref_d})
        assert pair_force(sim, -1e-7 * d / D, d)[0] > 0.0  # touch: the bridge forms
        return pair_force(sim, 0.1 * d, d)[0], sim.solvers["soil"].params.kappa

    f1, k1 = bridged_force(D)
    f2, k2 = bridged_force(2.0 * D)
    assert k1 == pytest.approx(15.0) and k2 == pytest.approx(15.0 * expect / 2.0)
    assert f1 > 0.0 and f2 / f1 == pytest.approx(expect, rel=1e-3)


def test_never_touched_pair_feels_nothing():
    V = host_volume(0.08)
    sc = float(cohesion.rupture_distance(V, 0.0))
    gap = 0.3 * sc
    h = 0.5 * (D + gap)
    sim = make([points([[-h, 0, 0.02], [h, 0, 0.02]])])
    x0 = sim.soil.x.numpy().copy()
    for _ in range(50):
        sim.step()
    assert np.all(sim.solvers["soil"].force.numpy()[:2] == 0.0)
    assert np.array_equal(sim.soil.x.numpy(), x0)


def test_saturation_scales_cohesion_by_region():
    """f = 1 - s (1 - saturated_cohesion_factor) per grain, the pair takes the mean (regions set s)."""
    fsat = 0.2
    sa, sb = 1.0, 0.5
    sim = make([points([[-R, 0, 0.02]], saturation=sa), points([[R, 0, 0.02]], saturation=sb)],
               soil={"saturated_cohesion_factor": fsat})
    assert sim.soil.saturation.numpy()[:2].tolist() == [sa, sb]
    V = host_volume(0.08)
    pair_force(sim, -1e-7)
    gap = 0.2 * float(cohesion.rupture_distance(V, 0.0))
    f = pair_force(sim, gap)[0]
    factor = 0.5 * ((1 - sa * (1 - fsat)) + (1 - sb * (1 - fsat)))
    assert f == pytest.approx(factor * float(cohesion.bridge_force(R, R, gap, V, 0.0, GAMMA, 15.0)), rel=1e-5)
    # fully saturated on both sides: exactly saturated_cohesion_factor times the unsaturated force
    sim.soil.saturation.assign(np.ones(2, np.float32))
    assert pair_force(sim, gap)[0] == pytest.approx(fsat * float(cohesion.bridge_force(R, R, gap, V, 0.0, GAMMA, 15.0)),
                                                    rel=1e-5)


@pytest.mark.parametrize("kappa,hangs", [(15.0, True), (0.0, False)])
def test_grain_hangs_under_a_fixed_grain_only_when_wet(kappa, hangs):
    """A grain touching the underside of a fixed grain: the bridge (15 x 2 pi R gamma ~ 30 m g) holds it;
    dry (kappa = 0) it falls away."""
    sim = make([points([[0, 0, 0.03]], fixed=True), points([[0, 0, 0.03 - D + 1e-6]])],
               soil={"kappa": kappa}, gravity=(0.0, 0.0, -9.81))
    for _ in range(int(0.05 / sim.dt)):
        sim.step()
    top, low = np.argsort(sim.soil.ids.numpy()[:2])  # the slots of the regions' grains (cell order)
    x = sim.soil.x.numpy()
    gap = x[top, 2] - x[low, 2] - D
    if hangs:
        assert gap < 0.0  # pulled into contact and held
        assert abs(float(sim.soil.v.numpy()[low, 2])) < 1e-3
    else:
        assert gap > 0.005  # fell: 1/2 g t^2 = 12 mm


def test_bridge_state_survives_checkpoint_bitwise():
    """A small wet cluster flying apart: the snapshot holds stretched bridges, and a run continued from the
    state arrays equals the original bitwise."""
    s = 0.999 * D
    pts = np.stack(np.meshgrid(*[np.arange(2) * s] * 3, indexing="ij"), -1).reshape(-1, 3) + [0.0, 0.0, 0.02]
    rng = np.random.default_rng(7)
    vel = (pts - pts.mean(0)) * 40.0 + rng.uniform(-0.01, 0.01, pts.shape)
    reg = [points(pts)]

    def start():
        sim = make(reg, soil={"kappa": 5.0})
        sim.soil.v.assign(vel.astype(np.float32))
        return sim

    sim = start()
    dem = sim.solvers["soil"]
    for _ in range(60):
        sim.step()
    st = dem.stats()
    assert st["bridges_apart"] > 0  # bridges between separated grains are in the snapshot
    snap = {k: a.numpy().copy() for k, a in sim.state_arrays().items()}
    assert "solver/soil/contact_flag" in snap and "solver/soil/bridge_count" in snap
    step0, t0 = sim.step_count, sim.time
    for _ in range(150):
        sim.step()
    ref = [sim.soil.x.numpy().copy(), sim.soil.v.numpy().copy(), dem.flag[dem.cur].numpy().copy()]
    sim2 = start()
    sim2.load_state(snap, time=t0, step=step0)
    for _ in range(150):
        sim2.step()
    d2 = sim2.solvers["soil"]
    assert np.array_equal(sim2.soil.x.numpy(), ref[0])
    assert np.array_equal(sim2.soil.v.numpy(), ref[1])
    assert np.array_equal(d2.flag[d2.cur].numpy(), ref[2])


def test_no_nan_at_contact_and_at_rupture_distance():
    V = host_volume(0.08)
    sc = float(cohesion.rupture_distance(V, 0.0))
    sim = make([points([[-R, 0, 0.02], [R, 0, 0.02]])])
    pair_force(sim, -1e-7)
    for gap in (0.0, np.float32(sc), sc * (1 - 1e-6), 1e-12):
        f = pair_force(sim, float(gap))
        assert np.all(np.isfinite(f))
        if f[0] != 0.0:
            pass
        else:  # dropped exactly at s_c: form it again for the next gap
            pair_force(sim, -1e-7)
    assert sim.check_guard() is None


def test_wet_scenes_ci_echo_cohesion(tmp_path):
    """Both wet scenes run at ci and echo kappa and water_content (and carry the dry twins' metrics)."""
    from warp_sphdem.scene.loading import load_scene

    for name, twin in (("repose-cylinder-wet", "repose-cylinder"), ("ground-collapse-wet", "ground-collapse-dry")):
        for preset in ("ci", "coarse"):
            wet, dry = load_scene(name, resolution=preset).scene, load_scene(twin, resolution=preset).scene
            assert wet.soil.diameter == dry.soil.diameter
            assert [(r.lo, r.hi, r.radius, r.height, r.spacing) for r in wet.regions] == \
                [(r.lo, r.hi, r.radius, r.height, r.spacing) for r in dry.regions]
            assert wet.domain.outlet == dry.domain.outlet and wet.domain.cylinders == dry.domain.cylinders
            assert wet.modules.cohesion and not dry.modules.cohesion and wet.soil.kappa == 7.0
    from warp_sphdem.cli import main

    out = tmp_path / "gcw"
    assert main(["run", "ground-collapse-wet", "--resolution", "ci", "--device", "cpu", "--quiet",
                 "--end-time", "0.1", "--out", str(out)]) == 0
    m = json.loads((out / "summary.json").read_text())["metrics"]
    # the calibrated kappa at 3 mm, scaled to the ci grains of 10 mm (soil.kappa_reference_diameter)
    assert m["kappa_scene"] == 7.0 and m["kappa_reference_diameter_m"] == 0.003
    assert m["kappa"] == pytest.approx(7.0 * 0.01 / 0.003) and m["water_content"] == pytest.approx(0.08)
    assert "discharge" in m and "moving_fraction_near_outlet" in m


def test_wet_column_stands_where_dry_collapses(tmp_path):
    """repose-cylinder(-wet) at ci: after the cylinder has cleared the column, the dry sand spreads into a
    low heap while the wet column (kappa = 15, Bond number ~ 4 at d = 8 mm) keeps most of its height. kappa
    is set to Table 1's 15 and held there (no scaling with the grain size: the scene's 7 would give 18.7), so
    that the column is not far inside the standing range."""
    from warp_sphdem.cli import main

    res = {}
    for name in ("repose-cylinder", "repose-cylinder-wet"):
        out = tmp_path / name
        assert main(["run", name, "--resolution", "ci", "--device", "cpu", "--quiet", "--out", str(out),
                     "--set", 'scene.metrics=["column_shape", "cohesion"]',
                     *(["--set", "soil.kappa_reference_diameter=0", "--set", "soil.kappa=15"]
                       if name.endswith("wet") else [])]) == 0
        res[name] = json.loads((out / "summary.json").read_text())["metrics"]
    dry, wet = res["repose-cylinder"], res["repose-cylinder-wet"]
    assert dry["column_drop_time_s"] is not None and dry["final_height_ratio"] < 0.5
    assert wet["final_height_ratio"] > 0.8
    assert wet["kappa"] == 15.0 and dry["kappa"] == 0.0


def test_sinking_reach_tells_a_spreading_crater_from_a_localised_one():
    """outlet_motion's sinking_reach: the horizontal reach of the sinking grains from the opening's centre
    line (the paper's Fig. 7 spread), pooled only after the opening breaks."""
    from types import SimpleNamespace

    from warp_sphdem.metrics.dem import OutletMotion
    from warp_sphdem.scene.loading import load_scene

    sc = load_scene("ground-collapse-dry", resolution="ci").scene
    xc, t_open = sc.domain.outlet.center[0], sc.domain.outlet.open_time
    sim = SimpleNamespace(scene=sc, gravity=(0.0, 0.0, -9.81), time=0.0)
    m = OutletMotion(sim)
    rng = np.random.default_rng(1)

    def frame(t, half_width, speed):
        n = 400
        x = np.zeros((n, 3), np.float32)
        x[:, 0] = xc + rng.uniform(-half_width, half_width, n)
        x[:, 1] = 0.025
        x[:, 2] = rng.uniform(0.01, 0.06, n)
        v = np.zeros((n, 3), np.float32)
        v[:, 2] = -speed
        sim.time = t
        m.frame(sim, {"soil": {"active": np.ones(n, np.int32), "position": x, "velocity": v}})

    frame(0.0, 0.15, 0.0)  # at rest
    frame(0.5 * t_open, 0.15, 1.0)  # the fill settling everywhere before the opening: not pooled
    frame(t_open + 0.1, 0.02, 0.5)  # only the grains over the opening sink
    frame(t_open + 0.2, 0.10, 0.5)  # the crater spreads
    r = m.result(sim)
    reach = dict((round(t, 6), w) for t, w in r["sinking_reach_m"])
    assert reach[0.0] is None  # nothing sinks
    assert 0.015 < reach[round(t_open + 0.1, 6)] < 0.02
    assert 0.08 < reach[round(t_open + 0.2, 6)] < 0.10
    # the settling frame before the opening (reach ~0.135 m) is left out of the largest reach
    assert 0.08 < r["sinking_reach_max_m"] < 0.10



def test_table_only_contact_kernel_where_the_table_covers_the_scene():
    """The DEM step compiles the contact kernel without the per-call toroid solve exactly where every
    bridge of the scene lies inside the bridge table (Table 1's wet sand), not for theta > 0.2 rad (no
    table) nor for a water content below the table's smallest volume; there it moves the grains bitwise
    as the kernel with the solve does."""
    from warp_sphdem.kernels.solvers.dem import contact as dc

    table = dc.contact_forces_kernel(table_only=True)
    solve = dc.contact_forces_kernel(table_only=False)
    assert table is not solve and table.module is not solve.module
    rng = np.random.default_rng(3)
    pts = [[(i - 1.5) * 0.99 * D, (j - 0.5) * 0.99 * D, R + k * 0.99 * D] for i in range(4) for j in range(2)
           for k in range(3)]
    pts = (np.asarray(pts) + rng.normal(0.0, 0.02 * D, (len(pts), 3))).tolist()

    def run(table_only, soil=None):
        sim = make([points(pts)], soil=soil, gravity=(0.0, 0.0, -9.81), walls=["z-"])
        if table_only is not None:  # the other kernel swapped into this solver
            sim.solvers["soil"].contact_kernel = dc.contact_forces_kernel(table_only=table_only)
        for _ in range(40):
            sim.step()
        return sim.solvers["soil"].contact_kernel, sim.soil.x.numpy().copy()

    k_auto, x_auto = run(None)
    k_solve, x_solve = run(False)
    assert k_auto is table and k_solve is solve
    assert np.array_equal(x_auto, x_solve) and not np.array_equal(x_auto, np.asarray(pts, np.float32))
    assert run(None, {"contact_angle": 0.4})[0] is solve
    assert run(None, {"water_content": 1e-6})[0] is solve
    assert run(None, {"water_content": 0.08, "diameter_spread": 0.3})[0] is table


def test_partner_saturation_enters_the_bridge_force():
    """On a wet cluster whose one half is saturated (``saturated_cohesion_factor`` 0.3), the grains move
    otherwise than with that half unsaturated: each pair's bridge force takes the mean of both particles'
    saturation scales."""
    rng = np.random.default_rng(5)
    pts = np.asarray([[(i - 1.5) * 0.99 * D, (j - 0.5) * 0.99 * D, R + k * 0.99 * D] for i in range(4)
                      for j in range(2) for k in range(3)])
    pts = pts + rng.normal(0.0, 0.02 * D, pts.shape)
    low, high = pts[pts[:, 0] < 0.0], pts[pts[:, 0] >= 0.0]

    def run(sat_high):
        sim = make([points(low, saturation=0.0), points(high, saturation=sat_high)],
                   soil={"saturated_cohesion_factor": 0.3}, gravity=(0.0, 0.0, -9.81), walls=["z-"])
        for _ in range(40):
            sim.step()
        return sim.soil.x.numpy().copy()

    assert not np.array_equal(run(1.0), run(0.0))  # the saturation did enter the force
