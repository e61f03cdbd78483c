"""Multigrid preconditioner of the PPE (warp_sphdem/solvers/multigrid.py), on each device of ``DEVICES``:
Galerkin levels against P^T K P built in numpy, each cycle a symmetric positive definite operator, the
solution that of Jacobi-CG and of a float64 direct solve, far fewer iterations, the 'auto' choice and its
input check."""

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES

from warp_sphdem.kernels.solvers import multigrid_block as mgb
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


@pytest.fixture(scope="module", params=[(d, c) for d in DEVICES for c in multigrid.CYCLES], ids="-".join)
def dam_mg(request):
    """(device, multigrid solver) of the dam's third PPE on each device and cycle (the cycle forced: the
    default differs by device)."""
    device, cycle = request.param
    s = _solver(_dam(ppe_preconditioner="multigrid"), device, steps=2, cycle=cycle)
    assert s.ppe.mg.cycle == cycle
    return device, s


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


def _level1_product(s):
    """Level 1 as P^T K P in float64 numpy: K's entries (ELL + diagonal) summed over (aggregate of the row,
    aggregate of the column), Dirichlet rows (aggregate -1) left out."""
    R, C, V = _csr(s)
    agg = s.ppe.mg.cell_of_rank.numpy()[: s.n]
    keep = (agg[R] >= 0) & (agg[C] >= 0)  # as the kernel: a column outside the aggregates adds nothing
    cells = s.ppe.mg.levels[0]["cells"]
    A1 = np.zeros((cells, cells))
    np.add.at(A1, (agg[R[keep]], agg[C[keep]]), V[keep])
    return A1


def test_levels_are_galerkin_products(dam_mg):
    _, s = dam_mg
    mg = s.ppe.mg
    assert s.preconditioner == "multigrid" and len(mg.levels) >= 3
    R, C, _ = _csr(s)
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
    l1 = mg.levels[0]
    A1 = _level1_product(s)
    D1 = _stencil_to_dense(l1["a"].numpy(), g.dims)
    # float32 sums of ~700 entries a cell: 1.3e-6 of the largest entry on the CPU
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
    _, s = dam_mg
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
    device, s_mg = dam_mg
    s_j = _solver(_dam(ppe_preconditioner="jacobi"), device, steps=2)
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


@pytest.mark.parametrize("device", DEVICES)
def test_auto_picks_by_device_and_size(device):
    # the GPU threshold must not leak into the CPU's choice, nor the CPU's into the GPU's
    rows = 12 * 8 * 16
    assert choose_preconditioner("auto", rows, False, min_rows_cpu=1000, min_rows_cuda=10**9) == "multigrid"
    assert choose_preconditioner("auto", rows, False, min_rows_cpu=2000, min_rows_cuda=1) == "jacobi"
    assert choose_preconditioner("auto", rows, True, min_rows_cpu=2000, min_rows_cuda=1) == "multigrid"
    assert choose_preconditioner("auto", rows, True, min_rows_cpu=1, min_rows_cuda=2000) == "jacobi"
    assert choose_preconditioner("jacobi", 10**9, True) == "jacobi"
    assert choose_preconditioner("multigrid", 1, False) == "multigrid"
    # the solver resolves the scene's "auto" so, with the default thresholds
    s = _solver(_dam(), device)
    assert s.n == rows and s.preconditioner == choose_preconditioner("auto", rows, device != "cpu")
    assert choose_preconditioner("auto", rows, False) == "jacobi"


def test_bad_preconditioner_is_a_config_error():
    with pytest.raises(SceneError, match="ppe_preconditioner"):
        _dam(ppe_preconditioner="ilu")


@pytest.mark.parametrize("cycle", multigrid.CYCLES)
def test_multigrid_step_solves_the_ppe_in_fewer_iterations_than_jacobi(device, cycle):
    """Three steps of the dam with the multigrid-preconditioned CG (on a GPU the whole step captured in one
    CUDA graph, the cycle inside Warp's capture_while CG; the cycle forced, the default differs by device)
    and with Jacobi-CG launched kernel by kernel, on the same device: each run's last pressures are the
    float64 direct solve of its last assembled PPE, and the multigrid needs far fewer iterations."""
    out = {}
    for pc in ("multigrid", "jacobi"):
        sim, s = _built(_dam(ppe_preconditioner=pc), device, cycle if pc == "multigrid" else None)
        assert s.preconditioner == pc and (pc == "jacobi" or s.ppe.mg.cycle == cycle)
        graph = device != "cpu" and pc == "multigrid"
        s.use_graph = graph
        for _ in range(3):
            s.step(sim.dt)
        assert (s._graph is not None) == graph
        st = s.stats()
        assert st["cg_unconverged_steps"] == 0 and st["cg_residual_rel_last"] <= 1e-6
        # K and b in particle order (perm: rank -> particle, as the pressures are written back)
        K, b = s.dense_operator()
        p_ref = np.linalg.solve(K, b)
        p = s.p.fields["pressure"].numpy()[: s.n].astype(np.float64)
        scale = np.abs(p_ref).max()
        # the float32 floor, not the tolerance 1e-6: on the CPU 7.9e-7 (v), 6.5e-7 (hybrid), 6.9e-7 (Jacobi)
        # of the scale, 5e-7 to 9e-7 at tolerance 1e-7 too (cond K ~ 4e4 makes cond x tol no bound)
        assert scale > 0 and np.abs(p - p_ref).max() <= 3e-6 * scale
        out[pc] = st
    # CPU: 12 (v) and 21 (hybrid) against 39.3 iterations a step
    its_j = out["jacobi"]["cg_iterations_mean"]
    assert its_j > 25 and out["multigrid"]["cg_iterations_mean"] <= {"v": 0.4, "hybrid": 0.7}[cycle] * its_j


def test_block_galerkin_is_deterministic_and_the_numpy_product(dam_mg):
    """Level 1 from ``galerkin_fine_block`` (on a GPU 32 lanes a cell and a tile reduction in a fixed tree
    order; on the CPU one lane summing the cell's rows in order) launched again on the same PPE and device:
    bitwise the level the setup built, and P^T K P of numpy to round-off."""
    device, s = dam_mg
    mg, ppe = s.ppe.mg, s.ppe
    l1 = mg.levels[0]
    a = wp.zeros_like(l1["a"])
    inv_d = wp.zeros_like(l1["inv_d"])
    wp.launch_tiled(mgb.galerkin_fine_block, dim=[l1["cells"]],
                    inputs=[mg.rank_lo, mg.rank_hi, mg.cell_of_rank, ppe.ell_cols, ppe.ell_vals, ppe.ell_len,
                            ppe.diag_r, l1["dims"], a, inv_d], block_dim=mgb.GALERKIN_BLOCK, device=device)
    a, inv_d = a.numpy(), inv_d.numpy()
    assert np.array_equal(a, l1["a"].numpy()) and np.array_equal(inv_d, l1["inv_d"].numpy())
    A1 = _level1_product(s)
    assert np.count_nonzero(A1) > 27 * 8
    # float32 sums in the kernel's order: 1.3e-6 of the largest entry on the CPU
    assert np.abs(_stencil_to_dense(a, s.grid.dims) - A1).max() <= 1e-5 * np.abs(A1).max()
    d = np.diag(A1)
    assert np.allclose(inv_d[d > 0], 1.0 / d[d > 0], rtol=1e-5) and (inv_d[d <= 0] == 0).all()


@pytest.mark.parametrize("device", DEVICES)
def test_default_cycle_by_device_and_size(device):
    assert choose_cycle(1536, False) == "hybrid" and choose_cycle(1, False) == "hybrid"
    # on a GPU by size: 1,536 rows
    assert choose_cycle(1536, True) == "v" and choose_cycle(1536, True, hybrid_min_rows_cuda=1000) == "hybrid"
    cycle = _solver(_dam(ppe_preconditioner="multigrid"), device).ppe.mg.cycle
    assert cycle == choose_cycle(1536, device != "cpu") == ("hybrid" if device == "cpu" else "v")


def test_pore_water_ppe_is_symmetric_and_the_multigrid_converges():
    """Pore water carries fitted masses m_j = eps_j rho_f V, and eq. 14's c_ij carries m_j: the rows
    scaled by m_i / m_0 make K symmetric (so CG applies), and the multigrid-preconditioned CG then
    converges on the coupled PPE as on clear water (unscaled, it ran to ppe_max_iterations)."""
    from warp_sphdem.scene.loading import load_scene

    sc = load_scene("ground-collapse", resolution="ci", overrides=["water.ppe_preconditioner=multigrid"],
                    gpu=False).scene
    sim = Simulation(sc, "cpu", log=lambda m: None)
    w = sim.solvers["water"]
    m = w.p.mass.numpy()[: w.n]
    assert m.max() / m.min() > 1.5  # the pore water's fitted masses: an unsymmetric eq. 14 unscaled
    for _ in range(3):
        sim.step()
    st = w.stats()
    assert w.preconditioner == "multigrid"
    assert st["cg_unconverged_steps"] == 0 and st["cg_iterations_max"] < 60
    K, b = w.dense_operator()
    assert np.abs(K - K.T).max() <= 1e-6 * np.abs(K).max()
    p_ref = np.linalg.solve(K, b)
    p = w.p.fields["pressure"].numpy()[: w.n].astype(np.float64)
    assert np.abs(p - p_ref).max() <= 3e-6 * np.abs(p_ref).max()
