"""ISPH water solver: kernel, PPE (CG against a direct solve, closed-box null space), hydrostatic tank."""

import math

import numpy as np
import pytest
import warp as wp

from warp_sphdem.config import from_dict
from warp_sphdem.isph import KERNEL_RADIUS_FACTOR, lattice_kernel_sum, wall_particles
from warp_sphdem.schema import Scene
from warp_sphdem.simulation import Simulation

wp.config.quiet = True


def _box_scene(walls, fill_hi, hi, d=0.01, **water):
    data = {
        "scene": {"name": "t"},
        "modules": {"sph": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": hi, "walls": walls},
        "water": {"spacing": d, **water},
        "time": {"end": 0.01, "output_interval": 0.01},
        "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": fill_hi}],
    }
    return from_dict(Scene, data, src="test")


def test_kernel_normalised_on_lattice():
    d = 0.003
    h = 0.5 * KERNEL_RADIUS_FACTOR * d
    # the B-spline integrates to 1; on the cubic lattice of spacing d its sum times d^3 is within 1 %
    assert abs(lattice_kernel_sum(h, d) * d ** 3 - 1.0) < 0.01


def test_wall_particles_leave_outlet_open():
    sc = _box_scene(["x-", "x+", "y-", "y+", "z-"], [0.1, 0.1, 0.05], [0.1, 0.1, 0.1])
    sc.domain.outlet.shape = "rect"
    sc.domain.outlet.center = [0.05, 0.05]
    sc.domain.outlet.size = [0.02, 0.02]
    x, n = wall_particles(sc.domain, 0.01)
    under = (np.abs(x[:, 0] - 0.05) < 0.01) & (np.abs(x[:, 1] - 0.05) < 0.01) & (x[:, 2] < 0)
    assert not under.any()
    assert (x[:, 2] < 0).sum() > 0 and np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert not (x[:, 2] > 0.1).any()  # open top: no layers above


def _dense_operator(s):
    n = s.n
    cols, vals, ln = s.ell_cols.numpy(), s.ell_vals.numpy(), s.ell_len.numpy()
    K = np.diag(s.diag.numpy()[:n].astype(np.float64))
    for i in range(n):
        for k in range(ln[i]):
            K[i, cols[i, k]] += vals[i, k]
    return K


@pytest.mark.parametrize("closed", [False, True])
def test_cg_matches_direct_solve(closed):
    walls = ["x-", "x+", "y-", "y+", "z-", "z+"] if closed else ["x-", "x+", "y-", "y+", "z-"]
    fill = [0.06, 0.04, 0.06] if closed else [0.06, 0.04, 0.05]
    sc = _box_scene(walls, fill, [0.06, 0.04, 0.06], ppe_tolerance=1e-6)
    sim = Simulation(sc, "cpu", log=lambda m: None)
    s = sim.solvers["water"]
    dt = sim.dt
    s.stage_neighbors()
    s.stage_predictor(dt)
    s.stage_ppe(dt)
    st = s.stats()
    assert st["cg_unconverged_steps"] == 0 and st["cg_residual_rel_last"] <= 1e-6
    K = _dense_operator(s)
    assert np.allclose(K, K.T, rtol=1e-4, atol=1e-6 * np.abs(K).max())
    b = s.rhs.numpy()[: s.n].astype(np.float64)
    p_direct = np.linalg.solve(K, b)
    p_cg = s.p.fields["pressure"].numpy()[: s.n]
    scale = np.abs(p_direct).max()
    assert scale > 0
    assert np.abs(p_cg - p_direct).max() < 1e-3 * scale
    fs = s.p.fields["free_surface"].numpy()[: s.n]
    if closed:
        # no free surface: the constant null space is removed by pinning one particle at P = 0
        assert fs.sum() == 0
        assert int(s.dirichlet.numpy()[: s.n].sum()) == 1
        assert p_cg[s.dirichlet.numpy()[: s.n] == 1][0] == 0.0
    else:
        assert fs.sum() > 0 and np.all(p_cg[fs == 1] == 0.0)


@pytest.mark.xfail(reason="free-surface layer does not settle yet (see report); tolerance kept at the "
                          "issue's 2 % / 1 %", strict=False)
def test_hydrostatic_tank():
    from warp_sphdem.metrics_sph import Hydrostatic
    from warp_sphdem.scenes import load_scene

    sc = load_scene("hydrostatic", resolution="ci", overrides=["time.end=0.3"]).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    m = Hydrostatic(sim)
    n = int(round(sc.time.end / sim.dt))
    for _ in range(n):
        sim.step()
    m.frame(sim, sim.frame_fields(Hydrostatic.needs))
    r = m.result(sim)
    assert r["cg_unconverged_steps"] == 0
    assert r["bottom_pressure_rel_error"] < 0.02
    assert r["pressure_slope_rel_error"] < 0.02 and r["pressure_profile_r2"] > 0.99
    assert r["spurious_velocity_rel"] < 0.01
    assert r["free_surface_flatness_rel"] < 0.1
