"""Multigrid preconditioner of the PPE (warp_sphdem/solvers/multigrid.py): Galerkin levels against P^T K P
built in numpy, each cycle a symmetric positive definite operator, the solution that of Jacobi-CG, far
fewer iterations, the 'auto' choice and its input check."""

import numpy as np
import pytest
import warp as wp

from warp_sphdem.scene.config import SceneError
from warp_sphdem.scene.config import from_dict
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation
from warp_sphdem.solvers import multigrid
from warp_sphdem.solvers.isph import IsphSolver
from warp_sphdem.solvers.isph_ppe import choose_cycle, choose_preconditioner

wp.config.quiet = True


def _dam(d=0.01, fill=(0.12, 0.08, 0.16), hi=(0.24, 0.08, 0.2), **water):
    data = {
        "scene": {"name": "t"},
        "modules": {"sph": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": list(hi), "walls": ["x-", "x+", "y-", "y+", "z-"]},
        "water": {"spacing": d, "ppe_tolerance": 1e-6, **water},
        "time": {"end": 0.01, "output_interval": 0.01},
        "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": list(fill)}],
    }
    return from_dict(Scene, data, src="test")


def _built(sc, device="cpu", cycle=None):
    """(simulation, water solver) of ``sc``; with ``cycle`` the solver is built again on the simulation's
    model and state with that multigrid cycle (the default cycle depends on the device)."""
    sim = Simulation(sc, device, log=lambda m: None)
    if cycle is None:
        return sim, sim.solvers["water"]
    return sim, IsphSolver(sim.model, sim.state, sim.control, multigrid_cycle=cycle, log=lambda m: None)


def _solver(sc, device="cpu", steps=0, cycle=None):
    """The water solver of ``sc`` after ``steps`` full steps and one more neighbour, predictor and PPE
    stage."""
    sim, s = _built(sc, device, cycle)
    for _ in range(steps):
        s.step(sim.dt)
    s.reset_stats()
    s.stage_neighbors()
    s.stage_predictor(sim.dt)
    s.stage_ppe(sim.dt)
    return s


@pytest.fixture(scope="module", params=multigrid.CYCLES)
def dam_mg(request):
    s = _solver(_dam(ppe_preconditioner="multigrid"), steps=2, cycle=request.param)
    assert s.ppe.mg.cycle == request.param
    return s


def _csr(s):
    """K (ELL + diagonal) in rank space as (rows, cols, vals) numpy triplets."""
    n, ppe = s.n, s.ppe
    cols, vals, ln = ppe.ell_cols.numpy()[:, :n], ppe.ell_vals.numpy()[:, :n], ppe.ell_len.numpy()[:n]
    mask = np.arange(cols.shape[0])[:, None] < ln[None, :]
    r = np.broadcast_to(np.arange(n)[None, :], cols.shape)[mask]
    return (np.concatenate([r, np.arange(n)]), np.concatenate([cols[mask], np.arange(n)]),
            np.concatenate([vals[mask], ppe.diag_r.numpy()[:n]]).astype(np.float64))


def _stencil_to_dense(a, dims):
    nx, ny, nz = dims
    cells = nx * ny * nz
    A = np.zeros((cells, cells))
    for c in range(cells):
        x, y, z = c % nx, (c // nx) % ny, c // (nx * ny)
        for o in range(27):
            if a[o, c] != 0.0:
                j = ((z + o // 9 - 1) * ny + (y + (o // 3) % 3 - 1)) * nx + (x + o % 3 - 1)
                A[c, j] += a[o, c]
    return A


def test_levels_are_galerkin_products(dam_mg):
    s = dam_mg
    mg = s.ppe.mg
    assert s.preconditioner == "multigrid" and len(mg.levels) >= 3
    R, C, V = _csr(s)
    agg = mg.cell_of_rank.numpy()[: s.n]
    perm = s.perm.numpy()[: s.n]
    dirichlet = s.dirichlet.numpy()[: s.n][perm] != 0
    # Dirichlet rows (free surface) in no aggregate; every other rank in the grid cell of its particle
    assert dirichlet.any() and (agg[dirichlet] == -1).all()
    g = s.grid
    q = np.floor((s.x_all.numpy()[perm] - np.array(g.view.lo, dtype=np.float64)) / g.cell_size).astype(int)
    nx, ny, _ = g.dims
    assert np.array_equal(agg[~dirichlet], ((q[:, 2] * ny + q[:, 1]) * nx + q[:, 0])[~dirichlet])
    # K has no coupling between Dirichlet rows and the rest, so the level is P^T K P over the others
    assert not (dirichlet[R] != dirichlet[C]).any()
    keep = ~dirichlet[R]
    l1 = mg.levels[0]
    A1 = np.zeros((l1["cells"], l1["cells"]))
    np.add.at(A1, (agg[R[keep]], agg[C[keep]]), V[keep])
    D1 = _stencil_to_dense(l1["a"].numpy(), g.dims)
    assert np.abs(D1 - A1).max() <= 1e-5 * np.abs(A1).max()
    for f, c in zip(mg.levels[:-1], mg.levels[1:]):
        df, dc = tuple(f["dims"]), tuple(c["dims"])
        Af = _stencil_to_dense(f["a"].numpy(), df)
        cell = np.arange(f["cells"])
        x, y, z = cell % df[0], (cell // df[0]) % df[1], cell // (df[0] * df[1])
        parent = ((z // 2) * dc[1] + y // 2) * dc[0] + x // 2
        P = np.zeros((f["cells"], c["cells"]))
        P[cell, parent] = 1.0
        Ac = _stencil_to_dense(c["a"].numpy(), dc)
        assert np.abs(Ac - P.T @ Af @ P).max() <= 1e-4 * np.abs(Af).max()
        inv = c["inv_d"].numpy()
        diag = np.diag(Ac)
        assert np.allclose(inv[diag > 0], 1.0 / diag[diag > 0], rtol=1e-5) and (inv[diag <= 0] == 0).all()


def test_vcycle_is_symmetric_positive_definite(dam_mg):
    s = dam_mg
    n, dev = s.n, s.device
    rng = np.random.default_rng(3)
    U = rng.standard_normal((4, n)).astype(np.float32)
    MU = []
    for u in U:
        z = wp.zeros(n, dtype=float, device=dev)
        s.ppe.mg.apply(wp.array(u, dtype=float, device=dev), z)
        MU.append(z.numpy().astype(np.float64))
    for i in range(4):
        assert U[i] @ MU[i] > 0.0
        for j in range(i + 1, 4):
            a, b = U[i] @ MU[j], U[j] @ MU[i]
            # round-off gives ~1e-9 here; a cycle whose post-smoother differs from its pre-smoother
            # (damping halved on the coarse levels) gives 4e-7 to 2e-6
            assert abs(a - b) <= 5e-8 * np.sqrt((U[i] @ MU[i]) * (U[j] @ MU[j]))


def test_same_pressure_as_jacobi_and_fewer_iterations(dam_mg):
    s_mg = dam_mg
    s_j = _solver(_dam(ppe_preconditioner="jacobi"), steps=2)
    assert s_j.preconditioner == "jacobi" and s_j.ppe.mg is None
    p_mg = s_mg.p.fields["pressure"].numpy()[: s_mg.n]
    p_j = s_j.p.fields["pressure"].numpy()[: s_j.n]
    scale = np.abs(p_j).max()
    assert scale > 0 and np.abs(p_mg - p_j).max() < 1e-4 * scale
    fs = s_mg.p.fields["free_surface"].numpy()[: s_mg.n]
    assert fs.sum() > 0 and np.all(p_mg[fs == 1] == 0.0)  # the free-surface condition exactly
    st_mg, st_j = s_mg.stats(), s_j.stats()
    assert st_mg["cg_unconverged_steps"] == 0 and st_mg["cg_residual_rel_last"] <= 1e-6
    assert st_j["cg_iterations_last"] > 25
    # the V-cycle: at most a third of Jacobi's; the hybrid cycle (no fine smoothing pass; 17 against 34 here)
    # at most 0.6
    frac = {"v": 1 / 3, "hybrid": 0.6}[s_mg.ppe.mg.cycle]
    assert st_mg["cg_iterations_last"] <= frac * st_j["cg_iterations_last"]


def test_auto_picks_by_device_and_size():
    # the GPU threshold must not leak into the CPU's choice, nor the CPU's into the GPU's
    rows = 12 * 8 * 16
    assert choose_preconditioner("auto", rows, False, min_rows_cpu=1000, min_rows_cuda=10**9) == "multigrid"
    assert choose_preconditioner("auto", rows, False, min_rows_cpu=2000, min_rows_cuda=1) == "jacobi"
    assert choose_preconditioner("auto", rows, True, min_rows_cpu=2000, min_rows_cuda=1) == "multigrid"
    assert choose_preconditioner("auto", rows, True, min_rows_cpu=1, min_rows_cuda=2000) == "jacobi"
    assert choose_preconditioner("jacobi", 10**9, True) == "jacobi"
    assert choose_preconditioner("multigrid", 1, False) == "multigrid"
    # the solver resolves the scene's "auto" so, with the default thresholds
    s = _solver(_dam())
    assert s.n == rows and s.preconditioner == choose_preconditioner("auto", rows, False) == "jacobi"
    if wp.get_cuda_device_count():
        assert _solver(_dam(), "cuda:0").preconditioner == choose_preconditioner("auto", rows, True)


def test_bad_preconditioner_is_a_config_error():
    with pytest.raises(SceneError, match="ppe_preconditioner"):
        _dam(ppe_preconditioner="ilu")


@pytest.mark.skipif(not wp.get_cuda_device_count(), reason="needs a GPU")
@pytest.mark.parametrize("cycle", multigrid.CYCLES)
def test_multigrid_on_cuda_in_the_step_graph_matches_the_cpu(cycle):
    """The whole step captured in one CUDA graph (the cycle inside Warp's capture_while CG) gives the CPU's
    pressures and iteration counts, for each cycle (forced: the default differs by device)."""
    out = {}
    for dev in ("cpu", "cuda:0"):
        sim, s = _built(_dam(ppe_preconditioner="multigrid"), dev, cycle)
        assert s.preconditioner == "multigrid" and s.ppe.mg.cycle == cycle
        for _ in range(3):
            s.step(sim.dt)
        if dev != "cpu":
            assert s._graph is not None
        out[dev] = (s.p.fields["pressure"].numpy()[: s.n].copy(), s.stats())
    (p_c, st_c), (p_g, st_g) = out["cpu"], out["cuda:0"]
    assert st_g["cg_unconverged_steps"] == 0 and abs(st_g["cg_iterations_mean"] - st_c["cg_iterations_mean"]) <= 2
    scale = np.abs(p_c).max()
    assert scale > 0 and np.abs(p_g - p_c).max() < 1e-3 * scale


@pytest.mark.skipif(not wp.get_cuda_device_count(), reason="needs a GPU")
@pytest.mark.parametrize("cycle", multigrid.CYCLES)
def test_multigrid_on_cuda_in_the_step_graph_matches_jacobi_cg_launched(cycle):
    """GPU only: the multigrid step captured in one CUDA graph against Jacobi-CG launched kernel by kernel,
    both on the GPU, after the same 3 steps: the same pressures to the tolerance's scale, and far fewer
    iterations."""
    out = {}
    for pc in ("multigrid", "jacobi"):
        sim, s = _built(_dam(ppe_preconditioner=pc), "cuda:0", cycle if pc == "multigrid" else None)
        assert s.preconditioner == pc
        s.use_graph = pc == "multigrid"
        for _ in range(3):
            s.step(sim.dt)
        assert (s._graph is not None) == (pc == "multigrid")
        out[pc] = (s.p.fields["pressure"].numpy()[: s.n].copy(), s.stats())
    (p_m, st_m), (p_j, st_j) = out["multigrid"], out["jacobi"]
    assert st_m["cg_unconverged_steps"] == 0 and st_j["cg_unconverged_steps"] == 0
    # CPU, same scene: 12 (v) and 21 (hybrid) against 39 iterations, pressures 1e-6 of the scale apart
    assert st_m["cg_iterations_mean"] <= {"v": 0.4, "hybrid": 0.7}[cycle] * st_j["cg_iterations_mean"]
    scale = np.abs(p_j).max()
    assert scale > 0 and np.abs(p_m - p_j).max() < 1e-4 * scale


@pytest.mark.skipif(not wp.get_cuda_device_count(), reason="needs a GPU")
def test_block_galerkin_on_cuda_matches_the_cpu():
    """Level 1 from ``galerkin_fine_block`` on a GPU (32 lanes a cell, a tile reduction) against the same
    kernel on the CPU (one lane a cell: the rows summed in order) on the same PPE: equal to round-off, and
    bitwise the same again on the GPU."""
    from warp_sphdem.kernels.solvers import multigrid_block as mgb

    s = _solver(_dam(ppe_preconditioner="multigrid"), "cuda:0", steps=2)
    mg, ppe = s.ppe.mg, s.ppe
    l1 = mg.levels[0]
    a_gpu = l1["a"].numpy().copy()
    args = [mg.rank_lo, mg.rank_hi, mg.cell_of_rank, ppe.ell_cols, ppe.ell_vals, ppe.ell_len, ppe.diag_r]

    def level1(device):
        a = wp.zeros(l1["a"].shape, dtype=float, device=device)
        inv_d = wp.zeros(l1["inv_d"].shape, dtype=float, device=device)
        wp.launch_tiled(mgb.galerkin_fine_block, dim=[l1["cells"]],
                        inputs=[wp.clone(x, device=device) for x in args] + [l1["dims"], a, inv_d],
                        block_dim=mgb.GALERKIN_BLOCK, device=device)
        return a.numpy(), inv_d.numpy()

    ref, ref_d = level1("cpu")
    again, _ = level1("cuda:0")
    assert np.abs(ref).max() > 0 and np.count_nonzero(ref) > 27
    assert np.abs(a_gpu - ref).max() <= 1e-5 * np.abs(ref).max()
    assert np.array_equal(again, a_gpu)
    assert np.allclose(l1["inv_d"].numpy(), ref_d, rtol=1e-5)


def test_default_cycle_by_device_and_size():
    assert _solver(_dam(ppe_preconditioner="multigrid")).ppe.mg.cycle == "hybrid" == choose_cycle(1536, False)
    assert choose_cycle(1, False) == "hybrid"
    # on a GPU by size: 1,536 rows
    assert choose_cycle(1536, True) == "v" and choose_cycle(1536, True, hybrid_min_rows_cuda=1000) == "hybrid"
    if wp.get_cuda_device_count():
        assert _solver(_dam(ppe_preconditioner="multigrid"), "cuda:0").ppe.mg.cycle == "v"
