"""ISPH water solver: kernel, PPE (CG against a direct solve, closed-box null space), hydrostatic tank."""


import numpy as np
import pytest
import warp as wp

from warp_sphdem.scene.config import from_dict
from warp_sphdem.solvers.isph import KERNEL_RADIUS_FACTOR
from warp_sphdem.solvers.isph import lattice_kernel_sum
from warp_sphdem.solvers.isph_walls import wall_particles
from warp_sphdem.scene.schema import Scene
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
    from warp_sphdem.model import build

    sc = _box_scene(["x-", "x+", "y-", "y+", "z-"], [0.1, 0.1, 0.05], [0.1, 0.1, 0.1])
    sc.domain.outlet.shape = "rect"
    sc.domain.outlet.center = [0.05, 0.05]
    sc.domain.outlet.size = [0.02, 0.02]
    model, _, _ = build(sc, "cpu")
    x, n = wall_particles(model, 0.01)
    under = (np.abs(x[:, 0] - 0.05) < 0.01) & (np.abs(x[:, 1] - 0.05) < 0.01) & (x[:, 2] < 0)
    assert not under.any()
    assert (x[:, 2] < 0).sum() > 0 and np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert not (x[:, 2] > 0.1).any()  # open top: no layers above


@pytest.mark.parametrize("preconditioner", ["jacobi", "multigrid"])
@pytest.mark.parametrize("closed", [False, True])
def test_cg_matches_direct_solve(closed, preconditioner):
    walls = ["x-", "x+", "y-", "y+", "z-", "z+"] if closed else ["x-", "x+", "y-", "y+", "z-"]
    fill = [0.06, 0.04, 0.06] if closed else [0.06, 0.04, 0.05]
    sc = _box_scene(walls, fill, [0.06, 0.04, 0.06], ppe_tolerance=1e-6, ppe_preconditioner=preconditioner)
    sim = Simulation(sc, "cpu", log=lambda m: None)
    s = sim.solvers["water"]
    assert s.preconditioner == preconditioner
    dt = sim.dt
    s.stage_neighbors()
    s.stage_predictor(dt)
    s.stage_ppe(dt)
    st = s.stats()
    assert st["cg_unconverged_steps"] == 0 and st["cg_residual_rel_last"] <= 1e-6
    K, b = s.dense_operator()
    assert np.allclose(K, K.T, rtol=1e-4, atol=1e-6 * np.abs(K).max())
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


def _first_ppe(sc):
    """The water solver of ``sc`` after one neighbour, predictor and PPE stage (CPU)."""
    sim = Simulation(sc, "cpu", log=lambda m: None)
    s = sim.solvers["water"]
    s.stage_neighbors()
    s.stage_predictor(sim.dt)
    s.stage_ppe(sim.dt)
    return s


def test_ell_rows_are_eq_14_recomputed_from_the_positions():
    """The ranked ELL rows hold c_ij of eq. 14 recomputed on the host from the positions (every pair of
    non-Dirichlet water particles within the kernel radius, at its ranks), and the system of those
    recomputed rows has the solution the solver found."""
    sc = _box_scene(["x-", "x+", "y-", "y+", "z-"], [0.06, 0.04, 0.05], [0.06, 0.04, 0.06], ppe_tolerance=1e-7)
    s = _first_ppe(sc)
    assert s.stats()["cg_unconverged_steps"] == 0
    n, prm = s.n, s.prm
    K, b = s.dense_operator()
    x = s.x_all.numpy()[:n].astype(np.float64)
    m = s.p.mass.numpy()[:n].astype(np.float64)
    rho = s.p.fields["density"].numpy()[:n].astype(np.float64)
    free = s.dirichlet.numpy()[:n] != 0
    xij = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(xij, axis=2)
    q = r / prm.h
    dwdr = np.where(q < 1.0, -3.0 * q + 2.25 * q ** 2, np.where(q < 2.0, -0.75 * (2.0 - q) ** 2, 0.0))
    dwdr /= np.pi * prm.h ** 4
    c = m[None, :] * (rho[:, None] + rho[None, :]) / (rho[:, None] * rho[None, :]) * r * dwdr / (r ** 2 + prm.eta2)
    off = ~np.eye(n, dtype=bool)
    couple = (r < prm.radius) & off & ~free[:, None] & ~free[None, :]
    K_host = np.where(couple, c, 0.0) + np.diag(np.diag(K))
    assert couple.sum() > 10 * n and np.abs(K[off] - K_host[off]).max() <= 1e-5 * np.abs(K).max()
    p = s.p.fields["pressure"].numpy()[:n]
    scale = np.abs(p).max()
    assert scale > 0 and np.abs(np.linalg.solve(K_host, b) - p).max() < 1e-4 * scale


def _ell_operator(ppe):
    from warp.optim.linear import LinearOperator

    from warp_sphdem.kernels.solvers import pcg as pcgk

    def matvec(x, y, z, alpha, beta):
        wp.launch(pcgk.ell_matvec, dim=ppe.n, inputs=[ppe.ell_cols, ppe.ell_vals, ppe.ell_len, ppe.diag_r, x, y, z,
                                                      float(alpha), float(beta)], device=ppe.device)

    return LinearOperator(shape=(ppe.n, ppe.n), dtype=wp.float32, device=ppe.device, matvec=matvec)


def test_fused_cg_solves_as_warps_cg():
    """warp_sphdem.solvers.pcg runs the same Jacobi-CG as warp.optim.linear.cg with its diagonal
    preconditioner (same stopping rule: the same iterations, the same P to round-off) on an assembled PPE,
    and is deterministic: two solves of one system agree bitwise."""
    from warp.optim.linear import aslinearoperator, cg

    from warp_sphdem.solvers.pcg import FusedCG

    sc = _box_scene(["x-", "x+", "y-", "y+", "z-"], [0.06, 0.04, 0.05], [0.06, 0.04, 0.06], ppe_tolerance=1e-6)
    s = _first_ppe(sc)
    st = s.stats()
    assert s.preconditioner == "jacobi" and st["cg_unconverged_steps"] == 0 and st["cg_residual_rel_last"] <= 1e-6
    ppe, n = s.ppe, s.n
    system = [ppe.ell_cols, ppe.ell_vals, ppe.ell_len, ppe.diag_r, ppe.inv_diag_r, ppe.rhs_r]
    out, its = [], []
    for _ in range(2):
        fcg = FusedCG(n, "cpu", 1e-6, 1000)
        x = wp.zeros(n, dtype=float, device="cpu")
        fcg.solve(*system, x)
        out.append(x.numpy().copy())
        its.append(fcg.iterations())
    assert np.array_equal(out[0], out[1]) and its[0] == its[1]
    x_w = wp.zeros(n, dtype=float, device="cpu")
    it_w, err, atol = cg(_ell_operator(ppe), ppe.rhs_r, x_w, tol=1e-6, atol=0.0, maxiter=1000,
                         M=aslinearoperator(ppe.inv_diag_r), check_every=1)
    p_w = x_w.numpy()
    scale = np.abs(p_w).max()
    assert err <= atol and scale > 0 and int(it_w) > 5
    assert abs(its[0] - int(it_w)) <= 1
    assert np.abs(out[0] - p_w).max() < 1e-5 * scale


def test_fused_cg_on_a_known_system_and_its_iteration_cap():
    """1-D Dirichlet Laplacian (tridiagonal 2, -1) in the slot-major ELL layout: the solution of K x = b,
    a warm start at the solution takes a few iterations at most, and maxiter stops an unconverged solve
    and is recorded as such."""
    from warp_sphdem.solvers.pcg import FusedCG

    for blocks in (None, 3):
        _known_system(FusedCG, blocks)


def _laplacian_2d(m):
    """The 5-point Dirichlet Laplacian of an m x m grid (4 on the diagonal, -1 to each grid neighbour): its
    off-diagonal entries in the slot-major ELL layout (cols, vals, row_len), and its product in float64."""
    n = m * m
    idx = np.arange(n).reshape(m, m)
    cols = np.zeros((4, n), np.int32)
    vals = np.zeros((4, n), np.float32)
    row_len = np.zeros(n, np.int32)
    for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        src = idx[max(0, -di):m - max(0, di), max(0, -dj):m - max(0, dj)].ravel()
        dst = idx[max(0, di):m - max(0, -di), max(0, dj):m - max(0, -dj)].ravel()
        cols[row_len[src], src] = dst
        vals[row_len[src], src] = -1.0
        row_len[src] += 1

    def matvec(x):
        X = x.reshape(m, m)
        Y = 4.0 * X
        Y[1:] -= X[:-1]
        Y[:-1] -= X[1:]
        Y[:, 1:] -= X[:, :-1]
        Y[:, :-1] -= X[:, 1:]
        return Y.ravel()

    return cols, vals, row_len, matvec


def _jacobi_cg_float64(matvec, diag, b, tol, maxiter):
    """Iterations of Jacobi-preconditioned CG in float64 from x = 0 with FusedCG's stopping rule: stop once
    the unpreconditioned r.r <= tol^2 b.b (tested before the first iteration and after each) or after
    ``maxiter``. The iterate itself is not needed for the count. Sums without BLAS (its threads stall a
    loaded CPU)."""
    r = b.astype(np.float64)
    z = r / diag
    p = z.copy()
    rz, rr, atol_sq = (r * z).sum(), (r * r).sum(), tol * tol * (r * r).sum()
    it = 0
    while it < maxiter and rr > atol_sq:
        q = matvec(p)
        r = r - (rz / (p * q).sum()) * q
        z = r / diag
        rz, rz_old, rr = (r * z).sum(), rz, (r * r).sum()
        p = z + (rz / rz_old) * p
        it += 1
    return it


def test_fused_cg_matches_a_float64_jacobi_cg(device):
    """The CG (on a GPU several blocks striding over the rows, the block sums re-summed by every block; on
    the CPU one block in order) on a 2-D Dirichlet Laplacian against float64 numpy: the iterations of the
    same Jacobi-CG with the same stopping rule, x the exact solution (the Laplacian diagonalised by the sine
    transform) to the float32 solve's accuracy; and solved again by the same solver, bitwise the same."""
    from warp_sphdem.solvers.pcg import FusedCG

    m = 220  # 48,400 rows: more rows than one block of threads per SM covers
    n, tol = m * m, 1e-6
    cols, vals, row_len, matvec = _laplacian_2d(m)
    b = np.random.default_rng(0).normal(size=n).astype(np.float32)
    it_ref = _jacobi_cg_float64(matvec, 4.0, b, tol, 2000)
    # the 1-D Laplacian tridiag(-1, 2, -1) = S diag(lam) S, S the (symmetric, orthogonal) sine transform
    k = np.arange(1, m + 1)
    S = np.sqrt(2.0 / (m + 1)) * np.sin(np.pi * np.outer(k, k) / (m + 1))
    lam = 2.0 - 2.0 * np.cos(np.pi * k / (m + 1))
    x_ref = (S @ ((S @ b.reshape(m, m).astype(np.float64) @ S) / (lam[:, None] + lam[None, :])) @ S).ravel()
    A = [wp.array(a, device=device) for a in (cols, vals, row_len, np.full(n, 4.0, np.float32),
                                               np.full(n, 0.25, np.float32), b)]
    cg = FusedCG(n, device, tol, 2000)
    if device != "cpu":
        assert cg.blocks > 1
    runs = []
    for _ in range(2):
        x = wp.zeros(n, dtype=float, device=device)
        cg.solve(*A, x)
        runs.append((cg.iterations(), x.numpy()))
    (it, xs), (it_again, xs_again) = runs
    assert it_again == it and np.array_equal(xs_again, xs)
    # CPU: 553 iterations in float32 against 551 in float64
    assert 50 < it_ref < 2000 and abs(it - it_ref) <= 6
    # CPU: 1.2e-5 of the scale (float64 CG with the same rule: 1.6e-6; float32 round-off leaves the true
    # residual at 2.8e-5 where the recurred one reads 1e-6)
    assert np.abs(xs - x_ref).max() <= 4e-5 * np.abs(x_ref).max()


def _known_system(FusedCG, blocks):
    """``blocks`` = 3 on the CPU runs the blocks one after another: a scalar that block 0 rewrites while the
    other blocks of the same launch still read it would differ there (the race a GPU hides by chance)."""
    n = 40
    cols = np.zeros((2, n), np.int32)
    vals = np.zeros((2, n), np.float32)
    row_len = np.zeros(n, np.int32)
    for r in range(n):
        for nb in (r - 1, r + 1):
            if 0 <= nb < n:
                cols[row_len[r], r], vals[row_len[r], r] = nb, -1.0
                row_len[r] += 1
    K = 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    x_ref = np.sin(np.linspace(0.0, 3.0, n)) + 0.1
    b = (K @ x_ref).astype(np.float32)
    A = [wp.array(a, device="cpu") for a in (cols, vals, row_len, np.full(n, 2.0, np.float32),
                                              np.full(n, 0.5, np.float32), b)]
    stats_i = wp.zeros(5, dtype=wp.int32, device="cpu")
    stats_f = wp.zeros(2, dtype=float, device="cpu")
    cg = FusedCG(n, "cpu", 1e-6, 200, blocks=blocks)
    x = wp.zeros(n, dtype=float, device="cpu")
    cg.solve(*A, x)
    cg.record(stats_i, stats_f)
    assert np.abs(x.numpy() - x_ref).max() < 1e-4
    cold = cg.iterations()
    x_again = wp.zeros(n, dtype=float, device="cpu")
    cg.solve(*A, x_again)  # the same solve on a used solver: no state of the last solve may leak in
    assert np.array_equal(x_again.numpy(), x.numpy()) and cg.iterations() == cold
    assert 0 < cold <= n  # CG's exact-arithmetic bound (n distinct eigenvalues)
    assert stats_i.numpy()[3] == 0 and stats_f.numpy()[1] <= 1e-6
    cg.solve(*A, x)  # warm start at the (float32) solution: a few iterations of round-off
    assert cg.iterations() <= cold // 2
    capped = FusedCG(n, "cpu", 1e-6, 3, blocks=blocks)
    x0 = wp.zeros(n, dtype=float, device="cpu")
    capped.solve(*A, x0)
    capped.record(stats_i, stats_f)
    assert capped.iterations() == 3 and stats_i.numpy()[3] == 1 and stats_f.numpy()[1] > 1e-6


def _run_metric(metric_cls, scene_name, overrides):
    from warp_sphdem.scene.loading import load_scene

    sc = load_scene(scene_name, resolution="ci", overrides=overrides).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    m = metric_cls(sim)
    every = max(1, int(round(sc.time.output_interval / sim.dt)))
    m.frame(sim, sim.frame_fields(metric_cls.needs))
    sim.run_until(sc.time.end, on_frame=lambda s: m.frame(s, s.frame_fields(metric_cls.needs)), frame_every=every)
    if sim.step_count % every != 0:
        m.frame(sim, sim.frame_fields(metric_cls.needs))
    return sim, m.result(sim)


@pytest.mark.parametrize("walls", ["mirror", "extrapolated"])
def test_hydrostatic_tank(walls):
    # both wall pressures (pairwise mirror; Adami et al. 2012 eq. 27, lagged one step) hold the tank at rest
    from warp_sphdem.metrics.sph import Hydrostatic

    sim, r = _run_metric(Hydrostatic, "hydrostatic", [f'water.wall_pressure="{walls}"'])
    # CG converged on every step of the run
    assert r["cg_unconverged_steps"] == 0 and r["cg_residual_rel_max"] <= sim.scene.water.ppe_tolerance * 1.01
    # bottom pressure within 2 % of rho g H, linear profile, still water, flat surface
    assert r["bottom_pressure_rel_error"] < 0.02
    assert r["pressure_slope_rel_error"] < 0.02 and r["pressure_profile_r2"] > 0.99
    assert r["spurious_velocity_rel"] < 0.01
    assert r["free_surface_flatness_rel"] < 0.1
    assert r["volume_drift_rel"] < 0.01


DAM_BREAK_TEST_RATIO = 12  # a/d of the test: the finest the CPU test budget affords (~2 min)


@pytest.fixture(scope="module")
def dam_break_ci():
    """Martin & Moyce (1952) dam break at a/d = 12, slab 4 particles thick (the validation
    case dam-break runs a/d = 8 and 16), run once for the tests below."""
    from warp_sphdem.metrics.sph import MARTIN_MOYCE_A
    from warp_sphdem.metrics.sph import DamBreak

    a = MARTIN_MOYCE_A
    d = a / DAM_BREAK_TEST_RATIO
    t = 4 * d
    over = [f"water.spacing={d}", f"domain.hi=[{6 * a}, {t}, {3 * a}]",
            f'regions=[{{phase = "water", shape = "box", lo = [0.0, 0.0, 0.0], hi = [{a}, {t}, {2 * a}]}}]']
    return _run_metric(DamBreak, "dam-break", over)


def test_dam_break_front_ci(dam_break_ci):
    sim, r = dam_break_ci
    assert r["cg_unconverged_steps"] == 0 and r["cg_residual_rel_max"] <= sim.scene.water.ppe_tolerance * 1.01
    assert r["front_points_compared"] >= 10
    assert r["front_rms_error"] < 0.2 and r["front_max_error"] < 0.4
    assert r["front"][0][1] == pytest.approx(1.0, abs=0.01)


def test_dam_break_volume_ci(dam_break_ci):
    # total volume from particle density within 1 % over the run (the corrector is not pairwise
    # conservative, so the particle-density volume drifts a little)
    sim, r = dam_break_ci
    assert r["volume_drift_rel"] < 0.01


def test_free_surface_flags_the_top_layer_only():
    # a still box of water against walls and floor: the top layer is free surface (P = 0), nothing against a
    # wall or the floor is (number-density ratio)
    d = 0.01
    sc = _box_scene(["x-", "x+", "y-", "y+", "z-"], [0.08, 0.06, 0.06], [0.08, 0.06, 0.1], d=d)
    sim = Simulation(sc, "cpu", log=lambda m: None)
    s = sim.solvers["water"]
    s.stage_neighbors()
    s.stage_predictor(sim.dt)
    z = sim.water.x.numpy()[:, 2]
    fs = sim.water.fields["free_surface"].numpy()
    top = z > z.max() - 0.5 * d
    assert fs[top].all()
    assert not fs[z < z.max() - 1.5 * d].any()


def test_neighbor_list_is_every_particle_within_the_kernel_radius():
    """The water's per-step list against brute force: for each water particle, exactly the water and wall
    particles closer than 2.4 d (itself included), each once, in the row of its cell-order rank."""
    d = 0.01
    sc = _box_scene(["x-", "x+", "y-", "z-"], [0.08, 0.06, 0.06], [0.1, 0.06, 0.1], d=d)
    sim = Simulation(sc, "cpu", log=lambda m: None)
    s = sim.solvers["water"]
    for _ in range(3):  # moved off the lattice, so distances near the radius occur
        s.step(sim.dt)
    s.stage_neighbors()
    n, tot = s.n, s.total
    x = s.x_all.numpy()[:tot]
    act = s.active_all.numpy()[:tot] != 0
    rank = s.rank_of.numpy()[:n]
    nbr, cnt = s.nl.nbr.numpy(), s.nl.count.numpy()
    assert sorted(rank) == list(range(n))
    d2 = ((x[:n, None, :] - x[None, :, :]) ** 2).sum(-1)  # float64 beside the kernel's float32
    r2 = s.radius ** 2
    for i in range(n):
        row = nbr[: cnt[rank[i]], rank[i]]
        assert len(set(row.tolist())) == len(row) and i in row
        want = set(np.nonzero((d2[i] < r2) & act)[0].tolist())
        got = set(row.tolist())
        # pairs within float32 round-off of the radius may fall either way
        edge = set(np.nonzero(np.abs(d2[i] - r2) < 1e-5 * r2)[0].tolist())
        assert want - edge <= got <= want | edge
    assert 40 <= cnt[:n].mean() <= 60 and not s.nl_overflow.numpy()[0]


def test_neighbor_list_overflow_stops_the_run_naming_the_key():
    from warp_sphdem.solvers.dem import ContactOverflow

    sc = _box_scene(["x-", "x+", "y-", "z-"], [0.05, 0.05, 0.05], [0.1, 0.06, 0.1], d=0.01, neighbor_capacity=20)
    sim = Simulation(sc, "cpu", log=lambda m: None)
    sim.step()
    with pytest.raises(ContactOverflow, match=r"water.neighbor_capacity: 20 .* set at least (\d+)"):
        sim.check_guard()
