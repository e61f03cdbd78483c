"""Numerical stability at the extremes of the parameter space: every case gives finite, bounded, physically
sensible results or is refused (exit 2) naming its key; docs/extremes.md tabulates the outcomes and bounds."""

import json
import math

import h5py
import numpy as np
import pytest

from warp_sphdem.cli import main
from warp_sphdem.solvers.closures import drag_coefficient
from warp_sphdem.solvers.closures import particle_drag_force
from warp_sphdem.cohesion import bridge_force
from warp_sphdem.solvers.cohesion import rupture_distance


def run_cli(tmp_path, scene, *args, name="run"):
    out = tmp_path / name
    code = main(["run", scene, "--device", "cpu", "--quiet", "--out", str(out), *args])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return code, out, summary


def last_frame(out, phase="soil"):
    with h5py.File(out / "frames.h5", "r") as f:
        key = sorted(f["frames"])[-1]
        g = f["frames"][key][phase]
        return {k: g[k][()] for k in g}


def assert_finite_in_box(fr, lo, hi, margin):
    live = fr["active"] != 0
    x = fr["position"][live]
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(fr["velocity"][live]))
    assert np.all(x >= np.asarray(lo) - margin) and np.all(x <= np.asarray(hi) + margin)


@pytest.mark.parametrize("e", [0.01, 0.99])
def test_restitution_extremes(tmp_path, e):
    # frames every 50 us: at e = 0.01 the rebound lasts only 0.6 ms
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", f"soil.restitution={e}",
                           "--set", "time.output_interval=5e-5")
    assert code == 0
    m = s["metrics"]
    assert math.isfinite(m["restitution_measured"])
    if e > 0.5:
        assert abs(m["restitution_measured"] - e) <= 0.01 * e
    else:
        # near-critical damping: the 6 mm/s rebound is of the order of g t_c, so gravity during the contact
        # (absent from eq. 26) takes a visible share; the grain must still leave the floor, slowly
        assert 0.0 < m["restitution_measured"] < 2.0 * e


def test_stiffness_x100_with_automatic_time_step(tmp_path):
    # a grain thrown at the floor from 0.1 mm and 50 steps per contact keep the 100x stiffer run short
    low = ["--end-time", "0.004", "--set",
           "regions=[{phase='soil', shape='points', points=[[0.0, 0.0, 0.0016]], velocity=[0.0, 0.0, -0.5]}]",
           "--set", "time.dem_steps_per_contact=50", "--set", "time.output_interval=2e-4"]
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "soil.stiffness=1e5", *low)
    assert code == 0
    # the automatic dt follows the contact time (t_c ~ 1/sqrt(k)): 10x smaller at 100x stiffness
    code0, out0, s0 = run_cli(tmp_path, "bounce", "--resolution", "ci", *low, name="base")
    assert s["dt"] == pytest.approx(s0["dt"] / 10.0, rel=0.05)  # both rounded to whole steps per frame
    assert abs(s["metrics"]["restitution_measured"] - 0.5) < 0.02


def test_requested_dt_above_limit_refused_or_reduced(tmp_path, capsys):
    code, out, _ = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "time.dt=1e-3",
                           "--set", "time.auto_dt=false", name="refused")
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "time.dt" in err and "stable limit" in err
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "time.dt=1e-3", name="reduced")
    assert code == 0 and s["dt"] < 1e-3
    assert "warning" in capsys.readouterr().err


def test_two_particles_at_the_same_position(tmp_path):
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set",
                           "regions=[{phase='soil', shape='points', points=[[0.0, 0.0, 0.01], [0.0, 0.0, 0.01]]}]")
    assert code in (0, 3)  # finite forces, or a clean divergence stop - never NaN in the output
    fr = last_frame(out)
    assert np.all(np.isfinite(fr["position"]))
    if code == 0:
        assert_finite_in_box(fr, [-0.01, -0.01, 0.0], [0.01, 0.01, 0.03], 0.003)


def test_particles_exactly_on_walls_and_outlet_edges(tmp_path):
    pts = "[[-0.01, 0.0, 0.0015], [0.01, 0.0, 0.0015], [0.0, 0.0, 0.0], [0.003, 0.0, 0.0015], [-0.003, 0.0, 0.0015]]"
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci",
                           "--set", f"regions=[{{phase='soil', shape='points', points={pts}}}]",
                           "--set", "domain.outlet={shape='rect', center=[0.0, 0.0], size=[0.006, 0.02]}")
    assert code == 0
    fr = last_frame(out)
    live = fr["active"] != 0
    assert np.all(np.isfinite(fr["position"]))
    # the grain centred on the outlet falls out and is retired (counted), the others stay inside
    assert (~live).sum() >= 1
    assert_finite_in_box(fr, [-0.01, -0.01, 0.0], [0.01, 0.01, 0.03], 1e-3)


def test_empty_scene(tmp_path):
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "regions=[]")
    assert code == 0
    assert s["particles"]["soil"] == 0 and s["steps"] > 0


def test_one_particle_scene(tmp_path):
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci")
    assert code == 0 and s["particles"]["soil"] == 1


def test_huge_domain_with_few_particles_keeps_memory_bounded(tmp_path):
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "domain.lo=[-5000.0, -5000.0, 0.0]",
                           "--set", "domain.hi=[5000.0, 5000.0, 5000.0]")
    assert code == 0
    # a dense 3 mm grid would need ~1e22 cells; the capped grid stays under 100 MiB
    assert s["device_bytes"] < 100 * 2 ** 20
    assert abs(s["metrics"]["restitution_measured"] - 0.5) < 0.01


def test_divergence_guard_exit_3_keeps_last_good_state(tmp_path, capsys):
    # a speed bound below what the drop reaches trips the guard: exit 3, a message naming phase, particle,
    # step and cause, and the last good state saved
    code, out, s = run_cli(tmp_path, "bounce", "--resolution", "ci", "--set", "time.speed_limit=0.3",
                           "--set", "time.guard_interval=5")
    assert code == 3
    err = capsys.readouterr().err
    assert "diverged at step" in err and "soil particle 0" in err and "likely cause" in err
    assert s["status"] == "diverged"
    with h5py.File(out / "last_good.h5", "r") as f:
        v = f["soil/v"][()]
        assert np.all(np.isfinite(v)) and np.linalg.norm(v[0]) <= 0.3
        assert f.attrs["step"] < int(err.split("diverged at step ")[1].split()[0])


def test_drag_law_extremes():
    eps = np.array([1e-3, 0.2, 0.8 - 1e-6, 0.8 + 1e-6, 1.0])
    for v in (0.0, 1e-12, 1e-3, 10.0):
        k = drag_coefficient(np.clip(eps, 0.2, 1.0), np.full(eps.shape, v))
        assert np.all(np.isfinite(k)) and np.all(k >= 0)
    assert np.all(np.isfinite(particle_drag_force(np.array([0.2, 0.5, 0.9999]), np.array([0.0, 1e-9, 5.0]))))


def test_liquid_bridge_at_rupture_distance():
    r, theta, gamma = 1.5e-3, 0.3, 0.0728
    vol = 1e-11
    sc = float(rupture_distance(vol, theta))
    f_at = bridge_force(r, r, sc * (1 - 1e-6), vol, theta, gamma)
    f_past = bridge_force(r, r, sc * (1 + 1e-6), vol, theta, gamma)
    assert np.isfinite(f_at) and f_at >= 0 and f_past == 0.0


def test_closed_box_full_of_water_no_free_surface():
    # no free surface: the PPE's constant-pressure null space must be removed (one particle pinned), and the
    # water at rest must stay at rest with a finite, hydrostatic-like pressure
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation

    data = {"scene": {"name": "closed"}, "modules": {"sph": True},
            "domain": {"lo": [0.0, 0.0, 0.0], "hi": [0.06, 0.04, 0.06], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
            "water": {"spacing": 0.01}, "time": {"end": 0.02, "output_interval": 0.01},
            "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [0.06, 0.04, 0.06]}]}
    sim = Simulation(from_dict(Scene, data), "cpu", log=lambda m: None)
    sim.run_until(0.02)
    p = sim.water
    st = sim.solvers["water"].stats()
    assert st["cg_unconverged_steps"] == 0
    assert p.fields["free_surface"].numpy()[: p.count].sum() == 0
    v = p.v.numpy()[: p.count]
    P = p.fields["pressure"].numpy()[: p.count]
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(P))
    assert np.abs(v).max() < 0.01 * math.sqrt(9.81 * 0.06)
    # pressure rises with depth by about rho g over the box height (the pinned particle sets the constant)
    z = p.x.numpy()[: p.count, 2]
    slope = np.polyfit(z, P, 1)[0]
    assert slope == pytest.approx(-1000.0 * 9.81, rel=0.1)


def test_porosity_clamped_near_zero_and_one():
    # porosity near 0 (grains packed far denser than possible) is clamped to coupling.porosity_min, and the
    # drag law stays finite there and at porosity 1 (clear water)
    eps_min = 0.2
    k = drag_coefficient(np.array([eps_min, 1.0]), np.array([1.0, 1.0]))
    assert np.all(np.isfinite(k)) and k[1] == 0.0 and k[0] > 0.0


# ---- water and coupled side: each case runs with a bounded error or is refused (exit 2) naming its key; the
# bounds below are those of docs/extremes.md

_DAM = {}


def dam_break(tmp_path_factory, name, *sets):
    """dam-break at ci to t = 0.1 s (T = 1.85), once per setting for the module."""
    if name not in _DAM:
        args = [a for s in sets for a in ("--set", s)]
        _DAM[name] = run_cli(tmp_path_factory.mktemp(name), "dam-break", "--resolution", "ci", "--end-time", "0.1",
                             *args)
    return _DAM[name]


def test_cfl_at_and_above_the_limit(tmp_path_factory, tmp_path, capsys):
    code0, _, base = dam_break(tmp_path_factory, "default")
    code, out, s = dam_break(tmp_path_factory, "cfl1", "time.cfl=1.0")
    assert code0 == 0 and code == 0 and s["status"] == "completed"
    # 5x the CFL number, capped by the output interval of 2.5 ms (whole steps per frame): 3x the step
    assert s["dt"] == pytest.approx(3.0 * base["dt"], rel=1e-9)
    m, m0 = s["metrics"], base["metrics"]
    # 3x the default step: the front within 0.01 a of the default's rms error against Martin & Moyce, the
    # volume within 3 % (the compression this step allows fills the neighbour list near its capacity: warned)
    assert abs(m["front_rms_error"] - m0["front_rms_error"]) < 0.01
    assert m["volume_drift_rel"] < 0.03 and m["density_interior_dev_max"] < 0.04
    assert all(w.startswith("water.neighbor_capacity:") for w in s["warnings"])
    code, out, _ = run_cli(tmp_path, "dam-break", "--resolution", "ci", "--set", "time.cfl=1.5", name="cfl15")
    assert code == 2 and not out.exists() and "time.cfl" in capsys.readouterr().err
    # a fixed step above the water's stable limit (2 x time.cfl) is refused, or reduced with a warning
    code, out, _ = run_cli(tmp_path, "dam-break", "--resolution", "ci", "--set", "time.dt=0.005",
                           "--set", "time.auto_dt=false", name="dt")
    err = capsys.readouterr().err
    assert code == 2 and not out.exists() and "time.dt" in err and "stable limit" in err and "water" in err


def test_viscosity_zero_and_hundred_times_water(tmp_path_factory):
    _, _, base = dam_break(tmp_path_factory, "default")
    code0, _, s0 = dam_break(tmp_path_factory, "nu0", "water.kinematic_viscosity=0")
    code1, _, s1 = dam_break(tmp_path_factory, "nu100", "water.kinematic_viscosity=1e-4")
    assert code0 == 0 and code1 == 0 and s0["warnings"] == [] and s1["warnings"] == []
    f = base["metrics"]["front"][-1][1]
    # inviscid: water's own viscosity is negligible at this scale (Re ~ 1e4): the same front to 0.5 %
    assert s0["metrics"]["front"][-1][1] == pytest.approx(f, rel=0.005)
    assert abs(s0["metrics"]["front_rms_error"] - base["metrics"]["front_rms_error"]) < 0.002
    # 100x: the front is held back (1.4 % at T = 1.85), never ahead; the volume stays within 1 %
    f1 = s1["metrics"]["front"][-1][1]
    assert 0.95 * f < f1 < 0.995 * f
    assert s1["metrics"]["front_rms_error"] < 0.05 and s1["metrics"]["volume_drift_rel"] < 0.01


def test_ppe_cap_of_one_iteration_is_warned_and_bounded(tmp_path_factory):
    _, _, base = dam_break(tmp_path_factory, "default")
    code, _, s = dam_break(tmp_path_factory, "cap1", "water.ppe_max_iterations=1")
    assert code == 0 and s["status"] == "completed"
    assert s["solver_stats"]["water"]["cg_unconverged_steps"] == s["steps"]
    assert any(w.startswith("PPE:") for w in s["warnings"])
    # one Jacobi-preconditioned step per solve: the pressure is far from solved (residual ~1), the front
    # stays within 0.03 a of the converged run's error, the volume within 2 %
    assert abs(s["metrics"]["front_rms_error"] - base["metrics"]["front_rms_error"]) < 0.03
    assert s["metrics"]["volume_drift_rel"] < 0.02


def test_ppe_tolerance_below_float32_floor(tmp_path_factory, tmp_path, capsys):
    code, out, _ = run_cli(tmp_path, "dam-break", "--resolution", "ci", "--set", "water.ppe_tolerance=1e-10",
                           name="tol10")
    assert code == 2 and not out.exists() and "water.ppe_tolerance" in capsys.readouterr().err
    _, _, base = dam_break(tmp_path_factory, "default")
    code, _, s = dam_break(tmp_path_factory, "tol8", "water.ppe_tolerance=1e-8")
    assert code == 0 and s["status"] == "completed"
    assert [w for w in s["warnings"] if w.startswith("water.ppe_tolerance:")]
    # more iterations for the same flow as 1e-6: the front agrees to 1e-6 a
    assert s["solver_stats"]["water"]["cg_iterations_mean"] > base["solver_stats"]["water"]["cg_iterations_mean"]
    assert s["metrics"]["front_rms_error"] == pytest.approx(base["metrics"]["front_rms_error"], abs=1e-6)


def test_float32_pressure_solve_true_residual_floor():
    # the floor the tolerance warning names: the CG's own residual reaches 1e-8, the true one stays near 2e-6
    from warp_sphdem.runner import PPE_FLOAT32_FLOOR
    from warp_sphdem.scene.loading import load_scene
    from warp_sphdem.simulation import Simulation

    sc = load_scene("dam-break", resolution="ci", overrides=["water.ppe_tolerance=1e-8"], gpu=False).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    w = sim.solvers["water"]
    for _ in range(10):
        sim.step()
    K, b = w.dense_operator()
    x = np.zeros(w.n)
    x[w.perm.numpy()[: w.n]] = w.ppe.x_r.numpy()[: w.n]
    true = np.linalg.norm(b - K @ x) / np.linalg.norm(b)
    assert w.stats()["cg_residual_rel_last"] <= 1e-8
    assert PPE_FLOAT32_FLOOR <= true < 5.0 * PPE_FLOAT32_FLOOR


def _sphere_ode(rho_s, eps, t_end, d=0.003, rho_f=1000.0, g=9.81, dt=1e-4):
    """Speed (m/s) at 0.01 s intervals of one sphere released from rest under its buoyant weight and the
    solver's own drag law at porosity eps (the reference of the settling-sphere metric, integrated)."""
    from warp_sphdem.solvers.closures import particle_drag_force

    vol = math.pi * d ** 3 / 6.0
    m, w = rho_s * vol, (rho_s - rho_f) * vol * g
    speeds = np.geomspace(1e-6, 5.0, 3000)
    drag = particle_drag_force(np.full_like(speeds, eps), speeds, d=d, rho_f=rho_f)
    v, out = 0.0, [0.0]
    per = int(round(0.01 / dt))
    for k in range(1, int(round(t_end / dt)) + 1):
        v += dt * (w - float(np.interp(v, speeds, drag))) / m
        if k % per == 0:
            out.append(v)
    return np.asarray(out)


@pytest.mark.parametrize("rho_s", [1050.0, 8000.0])
def test_soil_water_density_ratio(tmp_path, rho_s):
    # one sphere in the ci water column: ratio 1.05 (nearly neutrally buoyant: the explicit drag sets the DEM
    # sub-step) and 8 (reaches 0.77 m/s before the floor)
    code, out, s = run_cli(tmp_path, "settling-sphere", "--resolution", "ci", "--end-time", "0.2",
                           "--set", f"soil.density={rho_s}")
    assert code == 0 and s["status"] == "completed" and s["warnings"] == []
    curve = np.asarray(s["metrics"]["velocity_curve"])
    assert np.all(np.isfinite(curve))
    ref = _sphere_ode(rho_s, 0.995, 0.2)
    n = min(len(ref), len(curve))
    rel = curve[1:n, 1] / ref[1:n] - 1.0
    if rho_s > 2000.0:
        # within 2 % of the point-sphere equation of motion from 0.05 s to 0.2 s (1 % measured; 3 % at 0.01 s)
        assert np.all(np.abs(rel[4:]) < 0.02)
    else:
        # the start is quicker than the point sphere's (x4.8 at 0.01 s, +18 % at 0.1 s), then it closes
        # on the terminal speed: within 5 % of the integrated speed at 0.2 s, never above the terminal speed
        assert abs(rel[-1]) < 0.05 and rel[-1] < rel[len(rel) // 2] < rel[0]
        from warp_sphdem.solvers.closures import terminal_velocity

        assert curve[:, 1].max() < terminal_velocity(0.995, rho_s=rho_s)


def _energy(out):
    """(KE + gravitational PE) per frame of the soil (J, PE from z = 0), and the largest grain-grain and
    grain-floor overlap of the last frame relative to the mean diameter."""
    with h5py.File(out / "frames.h5", "r") as f:
        e = []
        for key in sorted(f["frames"]):
            g = f["frames"][key]["soil"]
            x, v = g["position"][()].astype(np.float64), g["velocity"][()].astype(np.float64)
            r = g["radius"][()].astype(np.float64)
            m = 2600.0 * 4.0 / 3.0 * math.pi * r ** 3
            e.append(0.5 * (m * (v ** 2).sum(1)).sum() + (m * 9.81 * x[:, 2]).sum())
    gap = np.linalg.norm(x[:, None] - x[None], axis=2) - (r[:, None] + r[None])
    np.fill_diagonal(gap, np.inf)
    d = 2.0 * r.mean()
    return np.asarray(e), max(-gap.min(), 0.0) / d, max((r - x[:, 2]).max(), 0.0) / d


def test_contact_stiffness_x10_x100_with_automatic_dt_in_a_packed_box(tmp_path):
    # 1,172 grains of 10 mm packed hcp at contact in the closed box of ground-collapse-dry (the outlet opens
    # at 0.3 s), 30 ms: the lattice settles against the walls and gravity compresses it
    box = ("regions=[{phase='soil', shape='box', lo=[0.0, 0.0, 0.0], hi=[0.3, 0.05, 0.07], spacing=0.01, "
           "packing='hcp'}]")
    runs = {}
    for k in (1e3, 1e4, 1e5):
        code, out, s = run_cli(tmp_path, "ground-collapse-dry", "--resolution", "ci", "--end-time", "0.03",
                               "--set", box, "--set", "soil.diameter_spread=0", "--set", "time.output_interval=0.005",
                               "--set", f"soil.stiffness={k}", name=f"k{k:g}")
        assert code == 0 and s["status"] == "completed" and s["warnings"] == []
        assert s["particles"]["soil"] >= 1000
        runs[k] = (s, *_energy(out))
    for k in (1e3, 1e4, 1e5):
        s, e, ovl, wall = runs[k]
        # no energy is created: kinetic + gravitational never above the start (the springs hold the rest)
        assert np.all(e <= e[0] + 1e-9 * abs(e[0]))
        if k > 1e3:
            # the automatic step follows the contact time, t_c ~ k^-1/2
            assert s["dt"] == pytest.approx(runs[k / 10][0]["dt"] / math.sqrt(10.0), rel=0.02)
            # the overlap falls with the stiffness: 6.2, then 4.7 times per decade (measured; sqrt(10) for an
            # impact, 10 at rest)
            assert ovl < runs[k / 10][2] / 3.0 and wall < runs[k / 10][3] / 3.0
    assert runs[1e3][2] < 0.01 and runs[1e5][2] < 5e-4


def test_kappa_100_with_30_percent_size_spread(tmp_path):
    # the coupled ground collapse at ci (kappa 100 at 3 mm is 333 at its 10 mm grains, Bond number ~58)
    code, out, s = run_cli(tmp_path, "ground-collapse", "--resolution", "ci", "--end-time", "0.2",
                           "--set", "soil.kappa=100", "--set", "soil.diameter_spread=0.3")
    assert code == 0 and s["status"] == "completed" and s["warnings"] == []
    m = s["metrics"]
    fr = last_frame(out)
    r = fr["radius"]
    assert r.max() / r.min() == pytest.approx(1.3 / 0.7, rel=0.05)
    live = fr["active"] != 0
    assert_finite_in_box(fr, [0.0, 0.0, 0.0], [0.3, 0.05, 0.25], 0.01)
    # mass: what left through the outlet and what is in the box add up to the fill
    ms = 2600.0 * 4.0 / 3.0 * math.pi * r.astype(np.float64) ** 3
    assert ms[~live].sum() == pytest.approx(m["discharged_soil_final_kg"], rel=1e-5)
    assert ms.sum() == pytest.approx(m["initial_soil_kg"], rel=1e-5)
    # no energy source: every grain slower than free fall through the box height
    assert np.linalg.norm(fr["velocity"][live], axis=1).max() < math.sqrt(2.0 * 9.81 * 0.25)
    wf = last_frame(out, "water")
    assert np.all(np.isfinite(wf["position"])) and np.all(np.isfinite(wf["velocity"]))


def test_water_column_falling_on_a_packed_bed(tmp_path):
    # ground-collapse at ci without the outlet: the settled bed to 40 mm, a 100 mm water column above it at
    # 0.1 m falls on it at 1.2 m/s (t = 0.12 s) and soaks in
    regions = ("regions=[{phase='soil', shape='box', lo=[0.0, 0.0, 0.0], hi=[0.3, 0.05, 0.042], spacing=0.0105, "
               "jitter=0.02}, {phase='water', shape='box', lo=[0.0, 0.0, 0.1], hi=[0.08, 0.05, 0.2]}]")
    code, out, s = run_cli(tmp_path, "ground-collapse", "--resolution", "ci", "--end-time", "0.2",
                           "--set", "domain.outlet={shape='none'}", "--set", regions,
                           "--set", "time.output_interval=0.01")
    assert code == 0 and s["status"] == "completed" and s["warnings"] == []
    with h5py.File(out / "frames.h5", "r") as f:
        keys = sorted(f["frames"])
        w0 = f["frames"][keys[0]]["water"]["position"][()].astype(np.float64)
        s0 = f["frames"][keys[0]]["soil"]
        top0 = float(np.percentile(s0["position"][()][:, 2] + s0["radius"][()], 95))
        for key in keys:
            g = f["frames"][key]
            t = float(g.attrs["time"])
            w, so = g["water"], g["soil"]
            xw, vw = w["position"][()].astype(np.float64), w["velocity"][()]
            assert w["active"][()].all() and so["active"][()].all()  # nothing leaves a closed box
            assert np.all(np.isfinite(xw)) and np.all(np.isfinite(vw))
            assert np.all(xw >= -1e-3) and np.all(xw <= np.array([0.3, 0.05, 0.25]) + 1e-3)
            # no energy source: no water faster than a fall from its top to the floor
            assert np.linalg.norm(vw, axis=1).max() < math.sqrt(2.0 * 9.81 * 0.2)
            if t <= 0.06:  # free fall of the column before it meets the bed: its centre drops g t^2 / 2
                assert w0[:, 2].mean() - xw[:, 2].mean() == pytest.approx(0.5 * 9.81 * t * t, abs=1e-3)
            xs = so["position"][()]
            assert np.all(np.isfinite(xs)) and np.all(xs[:, 2] > 0.0)
        # the water reached the bed and went in, and the bed's surface stayed within a grain of where it was
        assert (xw[:, 2] < top0).mean() > 0.2
        top = float(np.percentile(xs[:, 2] + so["radius"][()], 95))
        assert abs(top - top0) < 0.01
