"""SPH-DEM coupling (paper section 2, eq. 2-10, 20-21): action and reaction, porosity of a packed bed,
buoyancy in still water, the settling sphere against its drag law, the ground-collapse scene at ci.
CPU device, small particle counts.
"""

import json
import math

import numpy as np
import pytest
import warp as wp

from warp_sphdem.scene.config import from_dict
from warp_sphdem.runner import RunOptions, run
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation

D = 0.003
RHO_F = 1000.0
G = 9.81


def make(regions, *, lo=(0.0, 0.0, 0.0), hi=(0.03, 0.03, 0.03), walls=("x-", "x+", "y-", "y+", "z-"), **extra):
    data = {
        "scene": {"name": "test-coupling"},
        "modules": {"gravity": True, "dem": True, "sph": True, "coupling": True},
        "domain": {"lo": list(lo), "hi": list(hi), "walls": list(walls)},
        "soil": {"diameter": D},
        "water": {"spacing": D},
        "time": {"end": 1.0, "output_interval": 0.01},
        "regions": regions,
        **extra,
    }
    return Simulation(from_dict(Scene, data, src="test"), "cpu", log=lambda m: None)


def pts(phase, p):
    return {"phase": phase, "shape": "points", "points": np.asarray(p, dtype=float).tolist()}


def test_action_reaction_sums_to_zero():
    rng = np.random.default_rng(3)
    L = 0.03
    xs = rng.uniform(0.002, L - 0.002, (150, 3))
    xw = rng.uniform(0.001, L - 0.001, (200, 3))
    sim = make([pts("soil", xs), pts("water", xw)])
    c = sim.solvers["coupling"]
    sim.soil.v.assign(rng.normal(0.0, 0.1, (150, 3)).astype(np.float32))
    sim.water.v.assign(rng.normal(0.0, 0.1, (200, 3)).astype(np.float32))
    sim.water.fields["pressure"].assign(rng.uniform(0.0, 300.0, 200).astype(np.float32))
    c.update_porosity()
    fd = c.drag.numpy().astype(np.float64)
    ff = c.force_on_fluid.numpy().astype(np.float64)
    assert np.abs(fd).sum() > 0.0 and np.count_nonzero(np.linalg.norm(fd, axis=1)) > 100
    imbalance = np.linalg.norm(fd.sum(0) + ff.sum(0)) / np.abs(fd).sum()
    assert imbalance < 1e-6
    # the resistance field the ISPH predictor subtracts is the same force per unit mass
    gam = sim.water.fields["resistance"].numpy().astype(np.float64)
    m = sim.water.mass.numpy().astype(np.float64)
    np.testing.assert_allclose(-gam * m[:, None], ff, rtol=1e-5, atol=1e-12)


def test_porosity_of_packed_bed():
    # cubic lattice of 3 mm grains against the walls and the floor: solid fraction pi/6; water at rest in
    # the pores (porous region) and clear water above
    L = 0.03
    sim = make([{"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, 0.015], "fixed": True},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, 0.015], "porosity": 0.4764},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0.015], "hi": [L, L, 0.045]}],
               hi=(L, L, 0.05))
    eps = sim.water.fields["porosity"].numpy()
    x = sim.water.x.numpy()
    solid = math.pi / 6.0
    inside = x[:, 2] < 0.011  # more than a kernel radius below the bed top: walls and floor included
    assert inside.sum() > 100
    np.testing.assert_allclose(eps[inside], 1.0 - solid, rtol=0.03)
    wall = inside & ((x[:, 0] < 0.004) | (x[:, 0] > L - 0.004))
    assert wall.any()
    np.testing.assert_allclose(eps[wall], 1.0 - solid, rtol=0.03)  # mirror grains complete the support
    above = x[:, 2] > 0.015 + 2.4 * D
    assert np.all(eps[above] == 1.0)
    # a dense cluster is clamped to coupling.porosity_min
    c = np.array([0.015, 0.015, 0.015])
    cluster = c + np.random.default_rng(0).uniform(-0.001, 0.001, (40, 3))
    sim2 = make([pts("soil", cluster), pts("water", [c])], coupling={"porosity_min": 0.2})
    assert sim2.water.fields["porosity"].numpy()[0] == pytest.approx(0.2)


@pytest.mark.parametrize("where", ["interior", "near wall", "near surface"])
def test_buoyancy_in_still_water(where):
    # still water with its hydrostatic pressure P = rho g (H - z): a grain at rest feels rho_f g V_s
    # upward and no drag, also where the water's kernel support is cut by a wall or the free surface
    L, H = 0.03, 0.027
    g = {"interior": [0.015, 0.015, 0.012], "near wall": [0.0025, 0.015, 0.012],
         "near surface": [0.015, 0.015, 0.0235]}[where]
    sim = make([{"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, H]}, pts("soil", [g])],
               hi=(L, L, 0.04))
    xw = sim.water.x.numpy()
    sim.water.fields["pressure"].assign((RHO_F * G * (H - xw[:, 2])).astype(np.float32))
    c = sim.solvers["coupling"]
    c.update_porosity()
    vs = math.pi / 6.0 * D ** 3
    b = c.buoyancy.numpy()[0]
    assert b[2] == pytest.approx(RHO_F * G * vs, rel=0.02)
    assert abs(b[0]) < 0.02 * RHO_F * G * vs and abs(b[1]) < 0.02 * RHO_F * G * vs
    assert np.linalg.norm(c.drag.numpy()[0]) == 0.0
    assert sim.soil.saturation.numpy()[0] == pytest.approx(1.0)


def test_dry_grain_above_water_is_unsaturated_and_free():
    L, H = 0.03, 0.012
    sim = make([{"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, H]},
                pts("soil", [[0.015, 0.015, 0.025]])], hi=(L, L, 0.04))
    c = sim.solvers["coupling"]
    assert sim.soil.saturation.numpy()[0] == 0.0
    assert np.linalg.norm(c.buoyancy.numpy()[0]) == 0.0 and np.linalg.norm(c.drag.numpy()[0]) == 0.0


def _run(tmp_path, scene, *overrides, name="run"):
    res = run(RunOptions(scene=scene, resolution="ci", device="cpu", out=str(tmp_path / name), quiet=True,
                         overrides=list(overrides)))
    assert res.exit_code == 0, res.summary.get("message")
    return json.loads((tmp_path / name / "summary.json").read_text())


def test_settling_sphere_terminal_velocity(tmp_path):
    s = _run(tmp_path, "settling-sphere")
    m = s["metrics"]
    assert m["terminal_window_frames"] >= 5
    assert m["porosity_seen"] > 0.95
    assert m["terminal_velocity"] == pytest.approx(m["terminal_velocity_reference"], rel=0.05)
    # Wen-Yu at eps -> 1 is the single-sphere drag: close to Schiller-Naumann in an unbounded fluid
    assert m["terminal_velocity"] == pytest.approx(m["schiller_naumann_velocity"], rel=0.1)


def test_ground_collapse_ci_metrics(tmp_path):
    s = _run(tmp_path, "ground-collapse")
    m = s["metrics"]
    for k in ("discharged_soil_kg", "discharged_water_kg", "cavity_width_m", "surface_settlement_m"):
        assert isinstance(m[k], list) and len(m[k]) == s["frames"]
        assert all(len(row) == 2 and np.isfinite(row[1]) for row in m[k])
    assert m["discharged_water_kg"][-1][1] > 0.0  # water leaves through the opening
    assert m["discharged_soil_kg"][-1][1] > 0.0
    st = s["solver_stats"]["coupling"]
    assert st["momentum_imbalance_rel"] < 1e-5
    assert 0.0 < st["saturated_fraction"] < 1.0  # grains above the water table stay unsaturated
    # the cohesion the run used, scaled to the ci grain (kappa 7 at 3 mm, kappa_reference_diameter)
    assert m["kappa_scene"] == 7.0 and m["kappa"] == pytest.approx(7.0 * 0.01 / 0.003, rel=1e-6)
    assert m["bond_number"] > 1.0 and m["water_content"] == 0.08


def test_porous_hydrostatic_tank():
    # a tank whose lower half is a fixed packed bed (cubic lattice, porosity 1 - pi/6) under clear water:
    # the pressure is hydrostatic, rho_f g depth, through the bed and the water stays at rest. Wall
    # particles seen from the bed carry eps rho_f (eq. 2) and the wall Neumann mirror the porous
    # corrector's C_r / eps (eq. 17); without them the near-wall bed reads compressed and the floor
    # carries only eps / C_r of the column.
    L, Hb, H = 0.03, 0.015, 0.03
    sim = make([{"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, Hb], "fixed": True},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, Hb], "porosity": 0.4764},
                {"phase": "water", "shape": "box", "lo": [0, 0, Hb], "hi": [L, L, H]}], hi=(L, L, 0.04))
    sim.advance(60)
    x = sim.water.x.numpy().astype(np.float64)
    p = sim.water.fields["pressure"].numpy().astype(np.float64)
    v = sim.water.v.numpy().astype(np.float64)
    top = x[:, 2].max()  # the free-surface particles, Dirichlet P = 0
    bed = x[:, 2] < Hb  # every layer of the bed: walls and floor included
    assert bed.sum() > 200
    slope, icpt = np.polyfit(x[bed, 2], p[bed], 1)
    assert slope == pytest.approx(-RHO_F * G, rel=0.05)
    assert -icpt / slope == pytest.approx(top, abs=D)  # the bed's P(z) extrapolates to the water surface
    np.testing.assert_allclose(p[bed], RHO_F * G * (top - x[bed, 2]), rtol=0.08)
    u = math.sqrt(2.0 * G * H)
    assert np.abs(v).max() < 0.03 * u
    # no seepage beyond the start-up transient: the density relaxation (eq. 19) lifts the column a little
    # over these steps while the interface between the porous and the clear lattice settles
    assert abs(v[bed, 2].mean()) < 0.01 * u


def test_pore_water_at_rest_in_a_bed_with_wall_gaps():
    # a fixed bed held 1.5 mm off the side walls (grains 3 mm from them instead of touching): the pore space
    # next to the walls is larger than the bulk's, as in any packing against a wall (and in an hcp fill).
    # The porous water lattice is uniform for the nominal porosity, so each water particle is given the pore
    # water of its cell at set-up (CouplingSolver._initial_pore_water). Then no water particle inside the
    # bed reads as free surface and the saturated bed stays at rest at hydrostatic pressure.
    L, Hb, gap = 0.03, 0.015, 0.0015
    sim = make([{"phase": "soil", "shape": "box", "lo": [gap, gap, 0], "hi": [L - gap, L - gap, Hb], "fixed": True},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, Hb], "porosity": 0.4764}],
               hi=(L, L, 0.03))
    x0 = sim.water.x.numpy().astype(np.float64)
    eps = sim.water.fields["porosity"].numpy()
    wall = (np.minimum(x0[:, 0], L - x0[:, 0]) < 0.004) & (x0[:, 2] < Hb - 2.4 * D)
    assert wall.sum() > 20 and eps[wall].mean() > 1.1 * np.median(eps)  # the wall layer has more pore space

    def inner():
        x = sim.water.x.numpy().astype(np.float64)
        top = x[:, 2].max()
        return x, top, x[:, 2] < top - 2.4 * D  # below the surface layer: no free surface there

    sim.advance(10)
    x, top, inside = inner()
    assert inside.sum() > 100
    assert sim.water.fields["free_surface"].numpy()[inside].sum() == 0
    sim.advance(30)
    x, top, inside = inner()
    p = sim.water.fields["pressure"].numpy().astype(np.float64)
    v = sim.water.v.numpy().astype(np.float64)
    eps = sim.water.fields["porosity"].numpy()
    u = math.sqrt(2.0 * G * Hb)
    assert (np.linalg.norm(v, axis=1) / eps).max() < 0.1 * u  # intrinsic speed
    np.testing.assert_allclose(p[inside], RHO_F * G * (top - x[inside, 2]), atol=0.1 * RHO_F * G * top)


def test_dry_presettle_then_flood_stays_at_rest():
    # soil.settle_time: a loose fill (hcp at 1.11 d, sizes +-10 %) is deposited dry on the closed floor,
    # brought to rest, and only then given its pore water (at rest density in the settled bed). With
    # settle_time = 0 the flooded loose fill would compact under water in the first steps and squeeze its
    # pore water out; pre-settled, the water stays at rest at hydrostatic pressure (the floor layer's kernel
    # sum is cut, so the floor reads a little below the column's weight).
    L, Hw = 0.03, 0.012
    sim = make([{"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, 0.03], "packing": "hcp",
                 "spacing": 1.11 * D},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [L, L, Hw], "porosity": 0.45}],
               hi=(L, L, 0.04), soil={"diameter": D, "diameter_spread": 0.1, "settle_time": 0.15},
               time={"end": 1.0, "output_interval": 0.01, "dem_steps_per_contact": 10.0, "max_velocity": 0.3})
    assert sim.time == 0.0 and sim.step_count == 0
    assert np.abs(sim.soil.v.numpy()).max() == 0.0  # brought to rest
    assert sim.soil.x.numpy()[:, 2].max() < 0.03 - 0.5 * D  # the lattice top (~26 mm) has settled
    sim.advance(20)
    vw = np.linalg.norm(sim.water.v.numpy(), axis=1) / sim.water.fields["porosity"].numpy()
    vs = np.linalg.norm(sim.soil.v.numpy(), axis=1)
    p = sim.water.fields["pressure"].numpy()
    assert vw.max() < 0.15 * math.sqrt(2.0 * G * Hw)  # 0.07 m/s
    assert vs.max() < 0.05
    assert p.max() < 1.2 * RHO_F * G * Hw and p.min() > -0.2 * RHO_F * G * Hw


def test_pore_water_of_a_static_settled_bed_stays_quiet():
    # a settled 3 mm bed (dry pre-settle, grains then fixed) holding 4 cm of water, closed floor, in a 2 cm
    # column (walls and corners dominate): nothing should move. With eq. 13's gradient (the ground-collapse
    # setting) and the corrector's wall safeguard the water's rms speed decays; without the safeguard water
    # particles would walk out of the box through the floor at the corners
    w = 0.02
    sim = make([{"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [w, w, 0.06], "packing": "hcp",
                 "spacing": 1.11 * D},
                {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [w, w, 0.04], "porosity": 0.45}],
               hi=(w, w, 0.08), soil={"diameter": D, "diameter_spread": 0.1, "settle_time": 0.3},
               water={"spacing": D, "gradient_correction": False},
               time={"end": 1.0, "output_interval": 0.01, "dem_steps_per_contact": 10.0, "max_velocity": 0.3})
    sim.soil.fixed.assign(np.ones(sim.soil.fixed.shape[0], np.int32))

    def rms():
        v = np.linalg.norm(sim.water.v.numpy(), axis=1)
        return float(np.sqrt((v ** 2).mean()))

    z0 = sim.water.x.numpy()[:, 2].max()
    sim.advance(50)
    r1 = rms()
    sim.advance(50)
    r2 = rms()
    x = sim.water.x.numpy()
    u = math.sqrt(2.0 * G * 0.04)
    assert r2 < 0.03 * u  # 27 mm/s
    assert r2 < 1.1 * r1  # not growing
    assert x[:, 2].max() < z0 + 0.5 * D  # the water table does not climb
    assert x.min() >= 0.0 and x[:, :2].max() <= w  # none has left the box


def test_stray_water_is_not_flung_by_the_grains_around_it():
    # one water particle among 8 grains moving at 3 m/s (a stray pore-water particle in a flowing, dilated
    # bed by the opening): the explicit drag may at most bring the water to the grains' velocity in one step.
    # With the continuum water relaxation rate in the drag cap (no 1 / Shepard sum) the reaction of all 8
    # grains would land on this one particle and fling it far beyond the grains' speed
    c = np.array([0.015, 0.015, 0.015])
    corners = [(c + 0.6 * D * np.array([sx, sy, sz])).tolist() for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    data = {"scene": {"name": "stray"}, "modules": {"gravity": False, "dem": True, "sph": True, "coupling": True},
            "domain": {"lo": [0, 0, 0], "hi": [0.03, 0.03, 0.03], "walls": []},
            "soil": {"diameter": D}, "water": {"spacing": D},
            "time": {"end": 1.0, "output_interval": 0.01, "dt": 0.002},
            "regions": [{"phase": "soil", "shape": "points", "points": corners, "velocity": [3.0, 0.0, 0.0]},
                        {"phase": "water", "shape": "points", "points": [c.tolist()]}]}
    sim = Simulation(from_dict(Scene, data, src="test"), "cpu", log=lambda m: None)
    sim.step()
    vw = sim.water.v.numpy()[0]
    vs = sim.soil.v.numpy()
    assert 0.0 < vw[0] <= 3.0 * 1.01
    assert (vs[:, 0] > 0.0).all()  # the grains are slowed, not reversed


def test_fused_list_test_steps_exactly_as_the_separate_one():
    """The DEM sub-steps after the first take their Verlet-list test from the integrator
    (kernels.solvers.dem.integrate) instead of a separate pass: the same positions, so bitwise the same
    trajectory and the same rebuilds, also while grains leave through the opening and are retired."""
    from warp_sphdem.scene.loading import load_scene

    def run(force_full: bool):
        sim = Simulation(load_scene("ground-collapse", resolution="ci").scene, "cpu", log=lambda m: None)
        assert sim.substeps > 1
        if force_full:  # this solver's sub-steps each run the separate displacement pass
            dem = sim.solvers["soil"]
            step = dem.step
            dem.step = lambda dt, full_check=True: step(dt, True)
        sim.advance(12)
        soil = sim.phases["soil"]
        return soil.x.numpy().copy(), soil.active.numpy().copy(), sim.solvers["soil"].rebuilds

    xa, aa, ra = run(True)
    xb, ab, rb = run(False)
    assert ra == rb and ra > 12  # rebuilt within outer steps, not only at their start
    assert np.array_equal(aa, ab) and np.array_equal(xa, xb)


def test_cavity_over_a_plugged_opening_is_measured():
    """A hollow whose opening is plugged by fallen debris (the roof-collapse stage of paper 5.2) is still
    the cavity: void cells are found anywhere in the column above the opening, not only at the floor."""
    from warp_sphdem.metrics.coupled import cavity_shape

    d = 0.003
    g = np.stack(np.meshgrid(np.arange(0.0015, 0.3, d), np.arange(0.0015, 0.05, d), np.arange(0.0015, 0.2, d),
                             indexing="ij"), -1).reshape(-1, 3)
    xc = 0.15
    hollow = (np.abs(g[:, 0] - xc) < 0.04) & (g[:, 2] > 0.03) & (g[:, 2] < 0.09)  # 80 mm wide, 30-90 mm
    x = g[~hollow]
    r = np.full(len(x), 0.5 * d)
    lo, hi = (0.0, 0.0, 0.0), (0.3, 0.05, 0.25)
    cell = 2 * d
    ref = (cell / d) ** 2 * (0.05 / d)  # grains per full cell, all y
    cs = cavity_shape(x, r, lo, hi, cell, ref, xc - 0.015, xc + 0.015)
    assert 0.066 <= cs["width"] <= 0.09  # 6 mm cells: the part-filled edge cells are not void
    assert 0.085 <= cs["roof"] <= 0.096
    # with no hollow there is no cavity, plugged opening or not
    assert cavity_shape(g, np.full(len(g), 0.5 * d), lo, hi, cell, ref, xc - 0.015, xc + 0.015)["width"] == 0.0


def test_grouped_percentile_is_numpys_percentile_per_group():
    """The metric's one-sort percentile against ``np.percentile`` group by group: bitwise the same, ties,
    empty groups and the end percentiles included (the cavity and surface curves keep their values)."""
    from warp_sphdem.metrics.coupled import grouped_percentile

    rng = np.random.default_rng(0)
    for trial in range(120):
        n, groups = int(rng.integers(0, 200)), int(rng.integers(1, 10))
        g = rng.integers(0, groups, n)
        v = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3])
        if trial % 3 == 0:
            v = np.round(v, 1)
        q = float(rng.choice([0.0, 5.0, 50.0, 95.0, 99.9, 100.0]))
        ref = [np.percentile(v[g == k], q) if (g == k).any() else -1.0 for k in range(groups)]
        assert np.array_equal(grouped_percentile(g, v, groups, q, empty=-1.0), np.asarray(ref))


def test_roof_collapses_counts_each_rise_of_the_ceiling():
    """The repeated cycle of paper 5.2 (a roof falls in, the hollow re-arches higher, falls again) reads as
    one entry per rise of the ceiling by more than a cell; the hollow opening (0 -> first roof) and the
    one-cell flicker of the metric are not collapses. Series: roof heights of the seed scene at kappa 4 and 7
    (6 mm cells)."""
    from warp_sphdem.metrics.coupled import roof_collapses

    cell = 0.006
    k4 = [[0.0, 0.0], [0.04, 0.042], [0.08, 0.066], [0.12, 0.072], [0.16, 0.108], [0.2, 0.114], [0.24, 0.114]]
    k7 = [[0.0, 0.0], [0.04, 0.048], [0.08, 0.042], [0.12, 0.042], [0.16, 0.042], [0.2, 0.09], [0.24, 0.09]]
    assert [e[0] for e in roof_collapses(k4, cell)] == [0.08, 0.16]
    assert roof_collapses(k7, cell) == [[0.2, 0.042, 0.09]]
    assert roof_collapses([[0.0, 0.0], [0.04, 0.048], [0.08, 0.054], [0.12, 0.048]], cell) == []


def test_wall_safeguard_moves_only_particles_past_a_wall():
    """kernels.solvers.isph.corrector.keep_inside: a water particle past a solid wall plane goes back ``gap`` inside
    it and keeps no velocity into the wall; one still inside, however close, is left alone (clamping those
    too held the wall-side water of the permeameter column and cut its flux by up to 20 %); the floor over
    an open outlet lets particles through."""
    import warp as wp

    from warp_sphdem.kernels.guard import Boundary
    from warp_sphdem.kernels.solvers.isph.corrector import keep_inside

    @wp.kernel
    def apply(b: Boundary, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), gap: float):
        i = wp.tid()
        y, u = keep_inside(b, x[i], v[i], gap)
        x[i] = y
        v[i] = u

    sim = Simulation(from_dict(Scene, {
        "scene": {"name": "t"}, "modules": {"dem": True},
        "domain": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1], "walls": ["x-", "x+", "y-", "y+", "z-"],
                   "outlet": {"shape": "rect", "center": [0.05, 0.05], "size": [0.02, 0.02]}},
        "time": {"end": 0.1, "output_interval": 0.1},
        "regions": [{"phase": "soil", "shape": "points", "points": [[0.05, 0.05, 0.05]]}]}, src="t"), "cpu",
        log=lambda m: None)
    sim.outlet_open.fill_(1)
    gap = 3e-4
    pts = np.array([[-1e-4, 0.03, 0.03],   # past x-: back to gap, vx >= 0
                    [1e-4, 0.03, 0.03],    # inside, closer than gap: untouched
                    [0.1001, 0.03, 0.03],  # past x+
                    [0.03, 0.03, -1e-4],   # past the floor away from the outlet
                    [0.05, 0.05, -1e-4]],  # below the floor over the open outlet: leaves
                   np.float32)
    vel = np.tile(np.array([[-0.5, 0.2, -0.3]], np.float32), (5, 1))
    vel[2, 0] = 0.5
    x = wp.array(pts, dtype=wp.vec3, device="cpu")
    v = wp.array(vel, dtype=wp.vec3, device="cpu")
    wp.launch(apply, dim=5, inputs=[sim.boundary, x, v, gap], device="cpu")
    xo, vo = x.numpy(), v.numpy()
    assert xo[0, 0] == pytest.approx(gap) and vo[0, 0] == 0.0 and vo[0, 1] == pytest.approx(0.2)
    assert np.array_equal(xo[1], pts[1]) and np.array_equal(vo[1], vel[1])
    assert xo[2, 0] == pytest.approx(0.1 - gap) and vo[2, 0] == 0.0
    assert xo[3, 2] == pytest.approx(gap) and vo[3, 2] == 0.0
    assert np.array_equal(xo[4], pts[4]) and np.array_equal(vo[4], vel[4])
