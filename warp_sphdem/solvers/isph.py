"""The stabilised incompressible SPH water solver (paper sections 3.1-3.3; Asai et al. 2012).

One step of ``dt`` seconds, every stage on the device (no host read on a GPU, no allocation):

1. neighbours: pack water + wall/dummy positions, rebuild the :class:`~warp_sphdem.neighbors.NeighborGrid`
   (cell = kernel radius 2.4 d);
2. predictor: particle density, free-surface flags, eddy viscosity, v* (eq. 16);
3. PPE: assemble eq. 19 (Laplacian eq. 14, relaxation alpha = ``water.relaxation``), solve with
   conjugate gradients preconditioned as ``water.ppe_preconditioner`` says: "multigrid" (the default from
   ``MULTIGRID_MIN_ROWS_CUDA`` rows on a GPU and ``MULTIGRID_MIN_ROWS_CPU`` on the CPU) is
   ``warp.optim.linear.cg`` with one aggregation cycle of :class:`~warp_sphdem.solvers.multigrid.AggregationMultigrid`
   as M (the hybrid cycle on the CPU and from ``MULTIGRID_HYBRID_MIN_ROWS_CUDA`` rows on a GPU, the
   V-cycle below that, ``MULTIGRID_CYCLE``; iterations nearly independent of size); "jacobi" is
   Jacobi-preconditioned conjugate gradients (:class:`~warp_sphdem.solvers.pcg.FusedCG`, three launches per
   iteration; ``cg_impl="persistent"``: the same iteration in one launch with a grid barrier, for small
   systems where launch latency dominates, CPU-measured only so far (bench/NOTES.md), not the default;
   ``cg_impl="warp"``: ``warp.optim.linear.cg`` with its ``"diag"`` preconditioner, the same iteration and
   stopping rule), tolerance ``water.ppe_tolerance`` relative to |b|, at most ``water.ppe_max_iterations`` iterations; iterations and final residual are
   accumulated in device arrays that :meth:`IsphSolver.stats` reads;
4. corrector: eq. 17 and the position update x += dt v / eps.

Porosity enters every operator as the per-particle field ``porosity`` (1 for clear water) and the
porous resistance gamma of eq. 16 as the per-particle vec3 field ``resistance`` (per unit mass, m/s^2,
subtracted from g in the predictor; zero here); the coupling solver fills both. ``p.v`` holds the Darcy
velocity v_bar = eps v_f (eq. 1); particles move with the intrinsic velocity v_f = v_bar / eps.

Pressure gradient (corrector): by default (``water.gradient_correction = true``) the first-order
consistent gradient B_i^-T sum_j V_j (P_j - P_i) grad W (Bonet & Lok 1999; in ISPH Lind et al. 2012),
exact for a linear P even where the free surface cuts the support, so the surface layer at P = 0 is held
by the full rho g; eq. 17 is then used with 1/rho_f as written. With the switch off, eq. 13 as written
(symmetric form, divided by rho_i: pairwise momentum conservation), which gives a surface particle about
half of rho g. Measured (hydrostatic ci / dam break a/d = 8, 12, 16): eq. 13: 27 % spurious velocity
in the tank, dam-break volume drift 1.7 / 0.78 / 0.20 %; corrected: 0.03 % in the tank, drift
2.3 / 2.6 / 2.1 %; corrected on free-surface particles only: 6 % in the tank, 1.05 % at a/d = 8. The
corrected form is not pairwise conservative (the known reason for particle shifting in Lind et al. 2012,
not implemented), so the hydrostatic scene uses it (default) and the dam-break scene sets it off.

Density relaxation (eq. 19): applied to compression only (``ppe.density_error``), because the kernel sum
reads low near the free surface without any expansion.

Stability notes (hydrostatic tank, measured with the ``ci`` preset): (1) wall particles above the water
line carry the unclamped hydrostatic extension P_i + offset (negative there); a clamp at 0 makes them a
second free surface and pulls the near-surface pressure down; (2) the wall-normal Neumann condition is
linear for interior particles: clipping it to approach only left a lift-off mode that grew by ~7 % per
step at any dt (this was the instability with "smaller dt is worse"); only free-surface particles may
leave a wall.

Walls: every box face named in ``domain.walls`` gets ``WALL_LAYERS`` layers of fixed wall/dummy particles
on the water's lattice outside the box (kept out of the water ``Particles``). They complete the kernel
support (density, no false free surface), are at rest for viscosity (no-slip) and carry the mirrored
pressure of :func:`~warp_sphdem.kernels.solvers.isph.kernel.wall_pressure_offset` (Neumann condition: no leak;
for free-surface particles only approach is resisted, so the water surface can separate). The floor outlet
(``domain.outlet``) has no wall particles, so water falls through and ``kernels/guard.py`` retires it.
In a porous region a wall particle counts with the apparent density of the particle i that sees it (mass
eps_i rho_f d^3 in the density sum, the PPE and the corrector: eq. 2), and the Neumann part of the mirror
carries the porous corrector's C_r / eps (eq. 17), so a packed bed against a wall or on the floor is at
hydrostatic pressure and rest (tests/test_coupling.py::test_porous_hydrostatic_tank). Before, the walls
counted as clear water: a bed next to a wall read up to 2.4 eps rho_f (compression for eq. 19) and the
coarse ground collapse diverged at t = 0.2 s from pressure spikes in a floor corner.

Wall pressure (``water.wall_pressure``): ``"mirror"`` (default) is the pairwise mirror above, P_w = P_i +
offset for each water particle i, which assumes a hydrostatic slope along the wall. ``"extrapolated"`` is
Adami, Hu & Adams (2012, J. Comput. Phys. 231:7057) eq. 27: one pass over the wall particles
(``ppe.wall_pressure_extrapolate``, same neighbour grid) gives each its own P_w = Shepard average over the
water around it of P_f + the mirror offset f -> w, so a wall carries the field's actual slope along it. In
the PPE P_w is a known value (diag K and b; K stays symmetric, so CG with the Jacobi preconditioner
applies), with P_f lagged one step (the last solution) and the offsets from this step's v*; unknown wall
pressures would make K non-symmetric. ``WALL_PASSES`` = 2 (re-extrapolate from this step's P, re-solve)
changed the a/12 dam-break front by < 0.01 a: the lag is not an error source. The PPE converges in fewer
CG iterations with the known wall values (hydrostatic ci: 4.5 against 46 per step; dam break a/12: 16
against 44). Measured: hydrostatic ci passes with it (bottom pressure 1.3 %, spurious velocity 0.08 %);
the permeameter flux error against Ergun goes from -23 / -29 % to -9 / -18 %; but the a/12 dam-break
front runs ahead of Martin & Moyce (rms 0.29 against 0.06 with the mirror), independently of the slab
thickness (4 or 8 particles: 4.62 / 4.63 a at T = 3.3), where the mirror's front depends on it (4.16 / 4.24
a): the mirror's y-walls and floor carry no horizontal pressure slope, which slows the surge. Hence the
default stays ``"mirror"`` until the dam-break reference is settled.

CG on the CPU checks the residual every iteration on the host (CPU kernels are synchronous, so the
read stalls nothing); on CUDA the stopping test runs on the device (``wp.capture_while``, a conditional
graph node) so the step can be captured.

PPE operator (``ppe_mode``): ``"ell"`` (default) assembles K's rows once per step in rank space, the water
particles numbered in cell order (``fluid_ranks``: a scan over the grid's sorted slots), stored slot-major
for coalesced reads, and CG runs on rank-space vectors (b, diag and the warm start permuted in, P out), so
a product gathers from nearby memory whatever order the particles are stored in; ``"matrix_free"``
(``ppe_matvec`` recomputes c_ij each product, particle order); ``"bsr"`` builds a ``warp.sparse`` BSR
matrix from the ranked rows each step (``bsr_set_from_triplets``) and lets CG use ``bsr_mv``; it checks
convergence on the host and is not graph-captured, a comparison mode only. Measured in
``tools/bench_isph.py --ppe-modes`` (bench/NOTES.md).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import warp as wp
from warp.optim.linear import LinearOperator, aslinearoperator, cg
from warp.sparse import bsr_mv, bsr_set_from_triplets, bsr_zeros

from warp_sphdem.neighbors import NeighborGrid
from warp_sphdem.solvers.multigrid import AggregationMultigrid
from warp_sphdem.solvers.pcg import FusedCG
from warp_sphdem.kernels import guard
from warp_sphdem.kernels import neighbors as nbk
from warp_sphdem.kernels.solvers.isph import ppe as ppek
from warp_sphdem.kernels.solvers.isph import corrector as corr
from warp_sphdem.kernels.solvers.isph import predictor as pred
from warp_sphdem.kernels.solvers.isph.kernel import SphParams
from warp_sphdem.scene.schema import WALL_NAMES

__all__ = ["IsphSolver", "wall_particles", "lattice_kernel_sum", "KERNEL_RADIUS_FACTOR", "DT_LIMIT_FACTOR"]

KERNEL_RADIUS_FACTOR = 2.4  # kernel support radius / initial spacing d (paper section 3.2)
WALL_LAYERS = 3  # 3 d > 2.4 d: a full support even for water pressed 0.5 d into the wall layer
DT_LIMIT_FACTOR = 2.0  # dt_limit = 2 x dt_suggested (CFL up to 2 time.cfl, viscous up to 2 time.viscous_number)
# neighbour-list entries per water particle by default (``water.neighbor_capacity``): 2.4 d holds 57
# particles of the initial lattice, itself included; the ELL rows store at most one fewer off-diagonals
CORRECTION_DET_MIN = 0.05  # det B_i below which grad P stays uncorrected (a half support has det ~ 0.5)
PPE_MODE = "ell"  # see the module docstring
WALL_PASSES = 1  # PPE solves per step, each with wall pressures extrapolated from the last P (docstring)
PPE_MODES = ("ell", "matrix_free", "bsr")
# fused / cgcg / persistent: warp_sphdem.solvers.pcg's standard (3 launches per iteration), Chronopoulos-Gear (2) and
# one-launch (grid barrier) forms (ell mode only); warp: warp.optim.linear.cg
CG_IMPLS = ("fused", "cgcg", "persistent", "warp")
CG_IMPL = "fused"  # see the module docstring; "warp" for the benchmark's comparison
PRECONDITIONERS = ("multigrid", "jacobi")
# warp.optim.linear.cg renamed use_cuda_graph to use_graph (1.20 warns, 1.24 drops the old name)
_CG_GRAPH_KW = "use_graph" if "use_graph" in inspect.signature(cg).parameters else "use_cuda_graph"
PRECONDITIONER = None  # None: the scene's water.ppe_preconditioner; set to override it (benchmarks, tests)
# "auto" on the CPU: below this many rows the cycle's passes over the whole grid of cells cost more than the
# Jacobi iterations they save (coupled ci, 960 rows, tolerance 1e-4). With the neighbour list and the hybrid
# cycle (session 9, `tools/bench.py --only isph --isph-cg hybrid,fused`, two runs each) the multigrid step is
# ahead from ~4,400 rows: +7 to +18 % at 4,394 rows, +9 to +50 % at 8,192, tolerances 1e-6 and 1e-4; at 2,000
# rows the two runs disagree (-4 / +45 %). Session 8's threshold, 20,000 rows, was for the V-cycle and the
# 27-cell sweeps
MULTIGRID_MIN_ROWS_CPU = 4_000
# "auto" on a GPU, full dam-break step at 1e-6 with the neighbour list (Warp 1.20.1, session 10,
# bench/gpu-NVIDIA_H*-2026-12-17-isph*.json): Jacobi-CG leads at 1.9e5 rows (H200: 2.46e7 against 1.65e7
# particle-steps/s with the V-cycle: ~25 small launches an iteration against 135 Jacobi iterations), the
# multigrid from 3.9e5 (H100: 2.55e7 against 1.95e7; 3.2e7 against 1.5e7 at 1e6). The coupled seed, 13,013
# rows at 1e-4, stays on Jacobi-CG (session 9: 7.1 against 10.0 wall s per simulated s)
MULTIGRID_MIN_ROWS_CUDA = 300_000
# multigrid.CYCLES; None: "hybrid" on the CPU (measured there, dam break at 1e-6 with the neighbour list:
# 0.167 -> 0.135 s a step at 21,296 rows, 1.594 -> 1.037 s at 101,306, interleaved in one process); on a GPU
# "hybrid" from MULTIGRID_HYBRID_MIN_ROWS_CUDA rows and "v" below (one H100, session 10: v / hybrid 2.55e7 /
# 2.26e7 particle-steps/s at 3.9e5 rows, 3.24e7 / 3.25e7 at 9.9e5, 4.21e7 / 5.13e7 at 4.0e6: the hybrid cycle
# needs 1.4x the iterations at 0.56x the cost each once the fine ELL passes, not the launches, dominate);
# set it to force one (benchmarks, tests)
MULTIGRID_CYCLE = None
MULTIGRID_HYBRID_MIN_ROWS_CUDA = 1_000_000


def lattice_kernel_sum(h: float, d: float) -> float:
    """sum_j W(|x_j|, h) over a cubic lattice of spacing d including the origin (1/m^3)."""
    n = int(math.ceil(2.0 * h / d)) + 1
    a = np.arange(-n, n + 1) * d
    gx, gy, gz = np.meshgrid(a, a, a, indexing="ij")
    q = np.sqrt(gx ** 2 + gy ** 2 + gz ** 2).ravel() / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return float(w.sum() / (math.pi * h ** 3))


def wall_particles(domain, d: float, layers: int = WALL_LAYERS, *, outlet_cover: bool = False):
    """Positions and outward normals (numpy) of the wall/dummy particles of ``domain``.

    Each axis gets the lattice lo + (i + 1/2) d inside the box and ``layers`` layers beyond every face;
    a point is a wall particle when it lies beyond at least one wall face and beyond no open face, and
    is not under the floor outlet. The normal (pointing out of the water) is the normalised sum of the
    normals of the faces it lies beyond. ``outlet_cover=True`` returns instead the wall particles under the
    floor opening that the plain call leaves out: while ``domain.outlet.open_time`` has not passed they
    close the floor for the water as the DEM floor closes it for the grains.
    """
    lo = np.asarray(domain.lo, dtype=np.float64)
    hi = np.asarray(domain.hi, dtype=np.float64)
    axes = []
    for a in range(3):
        inner = lo[a] + (np.arange(int(math.floor((hi[a] - lo[a]) / d + 1e-9))) + 0.5) * d
        below = lo[a] - (np.arange(layers)[::-1] + 0.5) * d
        above = hi[a] + (np.arange(layers) + 0.5) * d
        axes.append(np.concatenate([below, inner, above]))
    g = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([c.ravel() for c in g], axis=1)
    wall = np.zeros(len(pts), dtype=bool)
    blocked = np.zeros(len(pts), dtype=bool)
    normal = np.zeros_like(pts)
    for f, name in enumerate(WALL_NAMES):
        a, upper = f // 2, f % 2 == 1
        beyond = pts[:, a] > hi[a] if upper else pts[:, a] < lo[a]
        if name in domain.walls:
            wall |= beyond
            normal[beyond, a] += 1.0 if upper else -1.0
        else:
            blocked |= beyond
    keep = wall & ~blocked
    under = np.zeros(len(pts), dtype=bool)
    o = domain.outlet
    if o.shape == "rect":
        c, s = o.center, o.size
        under = (pts[:, 0] > c[0] - 0.5 * s[0]) & (pts[:, 0] < c[0] + 0.5 * s[0]) & \
                (pts[:, 1] > c[1] - 0.5 * s[1]) & (pts[:, 1] < c[1] + 0.5 * s[1]) & (pts[:, 2] < lo[2])
    keep &= under if outlet_cover else ~under
    pts, normal = pts[keep], normal[keep]
    nn = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = normal / np.maximum(nn, 1e-30)
    return pts.astype(np.float32), normal.astype(np.float32)


class IsphSolver:
    """Water phase solver; see the module docstring. ``IsphSolver(sim, particles)``."""

    def __init__(self, sim, particles, *, ppe_mode: str | None = None, cg_impl: str | None = None,
                 preconditioner: str | None = None):
        self.sim = sim
        self.p = p = particles
        sc = sim.scene
        w = sc.water
        self.device = p.device
        self.d = d = float(w.spacing)
        self.h = 0.5 * KERNEL_RADIUS_FACTOR * d
        self.radius = KERNEL_RADIUS_FACTOR * d
        self.n = n = p.count
        self.ppe_mode = ppe_mode or PPE_MODE

        # fields others read or fill (output, coupling)
        p.add_field("porosity", float, init=np.ones(max(n, 1), np.float32))
        p.add_field("resistance", wp.vec3)
        p.add_field("pressure", float, state=True)
        p.add_field("density", float, init=np.full(max(n, 1), w.density, np.float32))
        p.add_field("free_surface", wp.int32)
        p.add_field("nu_t", float)

        xw, nw = wall_particles(sc.domain, d)
        self.cover = (0, 0)  # [start, end) in x_all of the outlet cover, switched off when the outlet opens
        # shut until open_time, or by the supply while it runs (close_outlet is valid only with a supply on)
        if sc.domain.outlet.shape == "rect" and (sc.domain.outlet.open_time > 0.0 or sc.water.supply.close_outlet):
            xc, nc = wall_particles(sc.domain, d, outlet_cover=True)
            self.cover = (n + len(xw), n + len(xw) + len(xc))
            xw, nw = np.concatenate([xw, xc]), np.concatenate([nw, nc])
        self.n_wall = nw_count = len(xw)
        tot = n + nw_count
        dev = self.device
        x0 = p.x.numpy()[:n]
        xa = np.zeros((max(tot, 1), 3), np.float32)
        xa[:n] = x0
        xa[n:tot] = xw
        self.x_all = wp.array(xa, dtype=wp.vec3, device=dev)
        self.active_all = wp.array(np.concatenate([np.ones(n, np.int32), np.ones(nw_count, np.int32)])
                                   if tot else np.zeros(1, np.int32), dtype=wp.int32, device=dev)
        self.wall_normal = wp.array(nw if nw_count else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=dev)
        dom = sc.domain
        pad = (WALL_LAYERS + 1) * d
        self.grid = NeighborGrid(np.asarray(dom.lo) - pad, np.asarray(dom.hi) + pad, self.radius, max(tot, 1),
                                 device=dev)
        self.total = tot

        prm = SphParams()
        prm.n_fluid = n
        prm.h = self.h
        prm.radius = self.radius
        prm.eta2 = 1.0e-4 * (0.5 * self.radius) ** 2
        prm.rho_f = float(w.density)
        prm.density_scale = 1.0 / (d ** 3 * lattice_kernel_sum(self.h, d))
        prm.wall_mass = float(w.density) * d ** 3
        prm.nu_w = float(w.kinematic_viscosity)
        prm.smagorinsky = float(w.smagorinsky)
        prm.delta = d
        prm.turbulence = 1 if sc.modules.turbulence else 0
        prm.fs_threshold = float(w.free_surface_threshold)
        prm.relaxation = float(w.relaxation)
        prm.gradient_correction = 1 if w.gradient_correction else 0
        prm.correction_det_min = CORRECTION_DET_MIN
        prm.gravity = sim.gravity
        self.prm = prm
        # the corrector's no-penetration safeguard (kernels.sph_corrector.keep_inside), m
        self.wall_gap = 0.1 * float(w.spacing)

        m = max(n, 1)
        self.v_star = wp.zeros(m, dtype=wp.vec3, device=dev)
        self.dirichlet = wp.ones(m, dtype=wp.int32, device=dev)
        self.fs_count = wp.zeros(1, dtype=wp.int32, device=dev)
        self.pin = wp.zeros(1, dtype=wp.int32, device=dev)
        self.have_p = wp.zeros(1, dtype=wp.int32, device=dev)
        self.wall_mode = wp.zeros(1, dtype=wp.int32, device=dev)
        self.wall_p = wp.zeros(max(nw_count, 1), dtype=float, device=dev)
        self.stats_i = wp.zeros(5, dtype=wp.int32, device=dev)
        self.stats_f = wp.zeros(2, dtype=float, device=dev)
        self.ell_cols = self.ell_vals = self.ell_len = None
        self.overflow = wp.zeros(1, dtype=wp.int32, device=dev)
        if self.ppe_mode not in PPE_MODES:
            raise ValueError(f"ppe_mode must be one of {PPE_MODES}, got {self.ppe_mode!r}")
        self.wall_passes = WALL_PASSES
        self.extrapolate_walls = w.wall_pressure == "extrapolated"
        self.ranked = self.ppe_mode in ("ell", "bsr")
        # b and diag K in particle order: the matrix-free mode's; the ranked modes assemble straight into
        # rank space (rhs_r, diag_r below)
        mp = 1 if self.ranked else m
        self.rhs = wp.zeros(mp, dtype=float, device=dev)
        self.diag = wp.ones(mp, dtype=float, device=dev)
        self.inv_diag = wp.ones(mp, dtype=float, device=dev)
        self._no_ell = [wp.zeros((1, 1), dtype=wp.int32, device=dev), wp.zeros((1, 1), dtype=float, device=dev),
                        wp.zeros(1, dtype=wp.int32, device=dev)]
        # the water in cell order (rank), every step: the neighbour list's rows and the PPE's
        t = max(tot, 1)
        self.slot_flag = wp.zeros(t, dtype=wp.int32, device=dev)
        self.slot_rank = wp.zeros(t, dtype=wp.int32, device=dev)
        self.rank_of = wp.zeros(m, dtype=wp.int32, device=dev)
        self.perm = wp.array(np.arange(m, dtype=np.int32), dtype=wp.int32, device=dev)
        # per-step neighbour list of the water (kernels.neighbors.build_neighbor_list): the sweeps of the
        # predictor, the PPE assembly and the corrector walk ~57 listed neighbours instead of the ~370
        # candidates of 27 cells
        self.nl_capacity = int(w.neighbor_capacity)
        nl = nbk.NeighborList()
        nl.nbr = wp.zeros((self.nl_capacity, m), dtype=wp.int32, device=dev)
        nl.count = wp.zeros(m, dtype=wp.int32, device=dev)
        nl.row_of_slot = self.slot_rank
        self.nl = nl
        self.nl_overflow = wp.zeros(2, dtype=wp.int32, device=dev)
        self._order_arrays = [self.slot_flag, self.slot_rank, self.rank_of, self.perm, nl.nbr, nl.count,
                               self.nl_overflow]
        if self.ranked:
            self.rhs_r = wp.zeros(m, dtype=float, device=dev)
            self.diag_r = wp.ones(m, dtype=float, device=dev)
            self.inv_diag_r = wp.ones(m, dtype=float, device=dev)
            self.x_r = wp.zeros(m, dtype=float, device=dev)
            self.ell_cols = wp.zeros((self.nl_capacity, m), dtype=wp.int32, device=dev)
            self.ell_vals = wp.zeros((self.nl_capacity, m), dtype=float, device=dev)
            self.ell_len = wp.zeros(m, dtype=wp.int32, device=dev)
            self._order_arrays += [self.rhs_r, self.diag_r, self.inv_diag_r, self.x_r]

        self.tol = float(w.ppe_tolerance)
        self.maxiter = int(w.ppe_max_iterations)
        self._check_every = 0 if dev.is_cuda else 1
        self.bsr = None
        if self.ppe_mode == "bsr":
            self.bsr = bsr_zeros(m, m, block_type=wp.float32, device=dev)
            nt = m * (self.nl_capacity + 1)
            self.t_rows = wp.zeros(nt, dtype=wp.int32, device=dev)
            self.t_cols = wp.zeros(nt, dtype=wp.int32, device=dev)
            self.t_vals = wp.zeros(nt, dtype=float, device=dev)
            self._check_every = 10  # the BSR topology is rebuilt on the host's schedule: no capture
        cg_impl = cg_impl or CG_IMPL
        if cg_impl not in CG_IMPLS:
            raise ValueError(f"cg_impl must be one of {CG_IMPLS}, got {cg_impl!r}")
        # the multigrid cycle works on the ranked ELL rows (cell order); other operators keep Jacobi
        pc = preconditioner or PRECONDITIONER or w.ppe_preconditioner
        if pc not in ("auto",) + PRECONDITIONERS:
            raise ValueError(f"preconditioner must be one of {('auto',) + PRECONDITIONERS}, got {pc!r}")
        if pc == "auto":
            pc = "multigrid" if n >= (MULTIGRID_MIN_ROWS_CUDA if dev.is_cuda else MULTIGRID_MIN_ROWS_CPU) else "jacobi"
        self.preconditioner = pc if self.ppe_mode == "ell" else "jacobi"
        self.mg = None
        if self.preconditioner == "multigrid":
            cycle = MULTIGRID_CYCLE or ("hybrid" if not dev.is_cuda or n >= MULTIGRID_HYBRID_MIN_ROWS_CUDA else "v")
            self.mg = AggregationMultigrid(self.grid, m, dev, cycle=cycle)
            cg_impl = "warp"  # the fused forms have Jacobi built in; Warp's CG takes any M
        self.cg_impl = cg_impl if self.ppe_mode == "ell" else "warp"
        self._fcg = self._cg = None
        if self.cg_impl != "warp":
            self._fcg = FusedCG(m, dev, self.tol, self.maxiter,
                                method={"fused": "standard"}.get(self.cg_impl, self.cg_impl))
        else:
            b, x, dinv = ((self.rhs_r, self.x_r, self.inv_diag_r) if self.ranked else
                          (self.rhs, p.fields["pressure"], self.inv_diag))
            A = LinearOperator(shape=(m, m), dtype=wp.float32, device=dev, matvec=self._matvec)
            M = (LinearOperator(shape=(m, m), dtype=wp.float32, device=dev, matvec=self.mg.matvec)
                 if self.mg is not None else aslinearoperator(dinv))
            self._cg = cg(A, b, x, tol=self.tol, atol=0.0, maxiter=self.maxiter, M=M,
                          check_every=self._check_every, run=False, **{_CG_GRAPH_KW: self.ppe_mode != "bsr"})
        self.h_water = self._water_height()
        self._graph = None
        self._graph_dt = None
        self.use_graph = dev.is_cuda and self.ppe_mode != "bsr"  # bsr: host-side topology and checks

    # ---- time step ------------------------------------------------------------------------------------
    def _water_height(self) -> float:
        if self.n == 0:
            return self.d
        z = self.p.x.numpy()[: self.n, 2][self.p.active.numpy()[: self.n] != 0]
        return float(z.max() - z.min()) + self.d if len(z) else self.d

    def velocity_scale(self) -> float:
        t = self.sim.scene.time
        if t.max_velocity > 0:
            return float(t.max_velocity)
        g = float(np.linalg.norm(np.asarray(self.sim.gravity, dtype=np.float64)))
        return max(math.sqrt(2.0 * g * self.h_water), 1e-6)

    def _limits(self):
        t = self.sim.scene.time
        nu = self.sim.scene.water.kinematic_viscosity
        cfl = t.cfl * self.d / self.velocity_scale()
        visc = t.viscous_number * self.d ** 2 / nu if nu > 0 else float("inf")
        return cfl, visc

    def dt_suggested(self) -> float:
        """min(cfl d / U, viscous_number d^2 / nu), U = time.max_velocity or sqrt(2 g H_water)."""
        return min(self._limits())

    def dt_limit(self) -> float:
        return DT_LIMIT_FACTOR * self.dt_suggested()

    def limit_reason(self) -> str:
        cfl, visc = self._limits()
        if cfl <= visc:
            return (f"CFL: {DT_LIMIT_FACTOR:g} x time.cfl x d / U with d = {self.d:.3g} m, "
                    f"U = {self.velocity_scale():.3g} m/s")
        return f"viscous: {DT_LIMIT_FACTOR:g} x time.viscous_number x d^2 / nu"

    # ---- the step ---------------------------------------------------------------------------------------
    def _launch(self, kernel, inputs, dim=None):
        wp.launch(kernel, dim=self.total if dim is None else dim, inputs=inputs, device=self.device)

    def stage_neighbors(self):
        p = self.p
        wp.launch(pred.pack_positions, dim=self.n, inputs=[p.x, p.active, self.n, self.x_all, self.active_all],
                  device=self.device)
        c0, c1 = self.cover
        if c1 > c0:
            wp.launch(guard.outlet_cover, dim=c1 - c0, inputs=[self.sim.outlet_open, c0, self.active_all],
                      device=self.device)
        self.grid.build(self.x_all, self.active_all, self.total)
        g = self.grid.view
        self._launch(ppek.fluid_flags, [g, self.prm.n_fluid, self.slot_flag])
        wp.utils.array_scan(self.slot_flag, self.slot_rank, inclusive=False)
        self._launch(ppek.fluid_ranks, [g, self.prm.n_fluid, self.slot_rank, self.rank_of, self.perm])
        self._launch(nbk.build_neighbor_list, [g, self.x_all, self.prm.n_fluid, self.radius, self.nl,
                                               self.nl_overflow])

    def stage_predictor(self, dt: float):
        p, f, g = self.p, self.p.fields, self.grid.view
        wp.launch(pred.reset_surface_counters, dim=1, inputs=[self.fs_count, self.pin], device=self.device)
        self._launch(pred.density_and_surface, [g, self.nl, self.prm, self.x_all, p.active, p.mass, f["porosity"], p.v,
                                                f["density"], f["free_surface"], f["nu_t"], self.fs_count, self.pin])
        self._launch(pred.predict_velocity, [g, self.nl, self.prm, self.x_all, p.active, p.mass, f["porosity"],
                                             f["resistance"], p.v, f["density"], f["nu_t"], float(dt), self.v_star])

    def stage_ppe(self, dt: float):
        p, f = self.p, self.p.fields
        wp.launch(ppek.mark_dirichlet, dim=self.n, inputs=[self.prm, p.active, f["free_surface"], self.fs_count,
                                                           self.pin, self.dirichlet], device=self.device)
        for k in range(self.wall_passes):
            self._solve_once(dt, assemble_offdiagonal=k == 0)

    def _solve_once(self, dt: float, assemble_offdiagonal: bool = True):
        """Wall pressures (Adami et al. 2012 eq. 27) from the last solved P (taken before the assembly zeroes
        the Dirichlet rows), b and diag K with them (and K's off-diagonal entries on the first pass, in the
        same kernel), CG. Only b and diag K depend on the wall pressures, so a further pass re-solves with
        walls extrapolated from this pass's P (warm start)."""
        p, f, g = self.p, self.p.fields, self.grid.view
        wp.launch(ppek.set_wall_mode, dim=1, inputs=[self.have_p, int(self.extrapolate_walls), self.wall_mode],
                  device=self.device)
        if self.n_wall > 0 and self.extrapolate_walls:
            self._launch(ppek.wall_pressure_extrapolate, [g, self.prm, self.x_all, self.wall_normal, p.active,
                                                          f["porosity"], f["pressure"], f["free_surface"],
                                                          self.v_star, float(dt), self.wall_p])
        if self.ranked:
            out = [self.rhs_r, self.diag_r, self.inv_diag_r, self.x_r]
            ell = [self.ell_cols, self.ell_vals, self.ell_len]
        else:
            out = [self.rhs, self.diag, self.inv_diag, f["pressure"]]
            ell = self._no_ell
        self._launch(ppek.ppe_assemble, [g, self.nl, self.prm, self.x_all, self.wall_normal, p.mass, f["porosity"],
                                         f["density"], self.v_star, float(dt), self.dirichlet, self.have_p,
                                         self.wall_mode, self.wall_p, f["pressure"], self.rank_of,
                                         int(self.ranked), int(self.ranked and assemble_offdiagonal),
                                         self.nl_capacity, *ell, self.overflow, *out])
        if self.ranked:
            if self.bsr is not None:
                wp.launch(ppek.ell_to_triplets, dim=self.n, inputs=[self.ell_cols, self.ell_vals, self.ell_len,
                                                                    self.diag_r, self.nl_capacity, self.t_rows,
                                                                    self.t_cols, self.t_vals], device=self.device)
                bsr_set_from_triplets(self.bsr, self.t_rows, self.t_cols, self.t_vals, prune_numerical_zeros=True)
        if self.mg is not None:
            self.mg.setup(self.slot_flag, self.slot_rank, self.perm, self.dirichlet, self.ell_cols, self.ell_vals,
                          self.ell_len, self.diag_r, self.inv_diag_r)
        if self._fcg is not None:
            self._fcg.solve(self.ell_cols, self.ell_vals, self.ell_len, self.diag_r, self.inv_diag_r, self.rhs_r,
                            self.x_r)
        else:
            out = self._cg()
        if self.ranked:
            wp.launch(ppek.from_rank_space, dim=self.n, inputs=[self.perm, self.x_r, f["pressure"]],
                      device=self.device)
        wp.launch(ppek.mark_pressure_known, dim=1, inputs=[self.have_p], device=self.device)
        if self._fcg is not None:
            self._fcg.record(self.stats_i, self.stats_f)
        elif self._check_every > 0:
            it, err, atol = out
            bnorm = atol / self.tol if self.tol > 0 else 1.0
            rel = err / bnorm if bnorm > 0 else 0.0
            wp.launch(ppek.record_cg_host, dim=1, inputs=[int(it), float(rel), int(err <= atol), self.stats_i,
                                                          self.stats_f], device=self.device)
        else:
            it, r2, a2 = out
            wp.launch(ppek.record_cg_device, dim=1, inputs=[it, r2, a2, self.tol, self.stats_i, self.stats_f],
                      device=self.device)

    def stage_corrector(self, dt: float):
        p, f, g = self.p, self.p.fields, self.grid.view
        self._launch(corr.correct_and_move, [g, self.nl, self.prm, self.x_all, self.wall_normal, p.active, p.mass,
                                             f["porosity"], f["density"], f["pressure"], f["free_surface"], self.v_star,
                                             self.wall_mode, self.wall_p, float(dt), self.sim.boundary,
                                             self.wall_gap, p.v, p.x])

    def _matvec(self, x, y, z, alpha, beta):
        if self.ppe_mode == "ell":
            wp.launch(ppek.ell_matvec, dim=max(self.n, 1),
                      inputs=[self.ell_cols, self.ell_vals, self.ell_len, self.diag_r, x, y, z,
                              float(alpha), float(beta)], device=self.device)
        elif self.ppe_mode == "bsr":
            if z.ptr != y.ptr and beta != 0.0:
                wp.copy(z, y)
            bsr_mv(self.bsr, x, z, alpha=float(alpha), beta=float(beta))
        else:
            p, f = self.p, self.p.fields
            self._launch(ppek.ppe_matvec, [self.grid.view, self.prm, self.x_all, p.mass, f["density"],
                                           self.dirichlet, self.diag, x, y, z, float(alpha), float(beta)])

    def _step_body(self, dt: float):
        self.stage_neighbors()
        self.stage_predictor(dt)
        self.stage_ppe(dt)
        self.stage_corrector(dt)

    def step(self, dt: float):
        if self.n == 0:
            return
        dev = self.device
        if self.use_graph and not dev.is_capturing:
            if self._graph is None or self._graph_dt != dt:
                try:
                    with wp.ScopedCapture(device=dev) as cap:
                        self._step_body(dt)
                    self._graph, self._graph_dt = cap.graph, dt
                except Exception as e:  # e.g. a driver without conditional graph nodes
                    self.sim.log(f"warning: ISPH step not graph-captured ({e}); running eagerly")
                    self.use_graph = False
                    self._graph = None
                    self._step_body(dt)
                    return
            wp.capture_launch(self._graph)
            return
        self._step_body(dt)

    def dense_operator(self):
        """(K, b) of the last assembled PPE in particle order as float64 numpy arrays (tests, small n)."""
        n = self.n
        if self.ranked:
            perm = self.perm.numpy()[:n]
            cols, vals, ln = self.ell_cols.numpy(), self.ell_vals.numpy(), self.ell_len.numpy()
            Kr = np.diag(self.diag_r.numpy()[:n].astype(np.float64))
            for r in range(n):
                for k in range(ln[r]):
                    Kr[r, cols[k, r]] += vals[k, r]
            K = np.zeros_like(Kr)
            K[np.ix_(perm, perm)] = Kr
            b = np.zeros(n)
            b[perm] = self.rhs_r.numpy()[:n]
        else:
            raise NotImplementedError("dense_operator needs an assembled mode ('ell' or 'bsr')")
        return K, b

    # ---- reporting --------------------------------------------------------------------------------------
    def check(self):
        """Raise :class:`~warp_sphdem.solvers.dem.ContactOverflow` if a neighbour-list build found more particles
        within the kernel radius than ``water.neighbor_capacity`` entries (host sync; the simulation calls it
        with the guard's check)."""
        from warp_sphdem.solvers.dem import ContactOverflow

        ov = self.nl_overflow.numpy()
        if ov[0]:
            raise ContactOverflow(
                f"{self.sim.scene.scene.name}: water.neighbor_capacity: {self.nl_capacity} neighbour-list "
                f"entries overflowed (a water particle had {int(ov[1])} particles within the kernel radius, "
                f"by step {self.sim.step_count}); allowed: 16 .. 512, set at least {int(ov[1])}")

    def list_fill(self) -> tuple[int, int]:
        """(longest neighbour list now, ``water.neighbor_capacity``): the run's near-capacity warning (host)."""
        return (int(self.nl.count.numpy().max()) if self.prm.n_fluid else 0), self.nl_capacity

    def stats(self) -> dict:
        si = self.stats_i.numpy()
        sf = self.stats_f.numpy()
        steps = int(si[0])
        return {
            "ppe_mode": self.ppe_mode,
            "ppe_preconditioner": self.preconditioner,
            "wall_particles": self.n_wall,
            "ppe_steps": steps,
            "cg_iterations_mean": float(si[1]) / steps if steps else 0.0,
            "cg_iterations_max": int(si[2]),
            "cg_unconverged_steps": int(si[3]),
            "cg_iterations_last": int(si[4]),
            "cg_residual_rel_max": float(sf[0]),
            "cg_residual_rel_last": float(sf[1]),
            "cg_tolerance": self.tol,
            "ell_overflow": int(self.overflow.numpy()[0]),
        }

    def reset_stats(self):
        self.stats_i.zero_()
        self.stats_f.zero_()

    def state_arrays(self) -> dict:
        return {"cg_stats_i": self.stats_i, "cg_stats_f": self.stats_f, "pressure_known": self.have_p}

    def device_bytes(self) -> int:
        arrs = [self.x_all, self.active_all, self.wall_normal, self.v_star, self.rhs, self.diag, self.inv_diag,
                self.dirichlet, self.fs_count, self.pin, self.have_p, self.stats_i, self.stats_f, self.overflow,
                self.wall_mode, self.wall_p]
        arrs += self._order_arrays
        if self.ell_cols is not None:
            arrs += [self.ell_cols, self.ell_vals, self.ell_len]
        total = sum(int(a.capacity) for a in arrs) + int(self.grid.bytes)
        if self.mg is not None:
            total += self.mg.bytes()
        if self._fcg is not None:
            return total + self._fcg.device_bytes()
        c = self._cg
        for name in ("_r_and_z_buf", "_p_and_Ap", "_residuals"):
            a = getattr(c, name, None)
            if a is not None:
                total += int(a.capacity)
        return total
