"""The stabilised incompressible SPH water solver (paper sections 3.1-3.3; Asai et al. 2012).

One step of ``dt`` seconds, every stage on the device (no host read on a GPU, no allocation; on CUDA the
step is one captured graph):

1. neighbours: pack water and wall/dummy positions (:mod:`~warp_sphdem.solvers.isph_walls`), rebuild the
   grid (cell = kernel radius 2.4 d), number the water in cell order, list each particle's neighbours;
2. predictor: particle density (eq. 11), free-surface flags, eddy viscosity, v* (eq. 16);
3. PPE: eq. 19 with the divergence of eq. 12 and the Laplacian of eq. 14, relaxation alpha =
   ``water.relaxation``, solved by conjugate gradients (:mod:`~warp_sphdem.solvers.isph_ppe`);
4. corrector: eq. 17 with the pressure gradient below, and the position update x += dt v / eps.

Porosity enters every operator as the field ``porosity`` (1 for clear water) and the porous resistance
gamma of eq. 16 as the vec3 field ``resistance`` (m/s^2); the coupling solver fills both. ``p.v`` is the
Darcy velocity v_bar = eps v_f (eq. 1); particles move with v_f = v_bar / eps.

Why so: with ``water.gradient_correction`` grad P is the first-order consistent B_i^-T sum_j V_j (P_j -
P_i) grad W (Bonet & Lok 1999; in ISPH Lind et al. 2012), exact for a linear P where the free surface cuts
the support, so the surface layer at P = 0 is held by the full rho g; it is not pairwise conservative, so
the dam-break scene uses eq. 13 as written (symmetric, over rho_i). The relaxation of eq. 19 acts on
compression only (near the surface the kernel sum reads low without expansion). Wall particles carry the
unclamped extension of the water's pressure (a clamp at 0 above the water line is a second free surface),
with a wall-normal Neumann part linear inside the water (clipped to approach only it leaves a growing
lift-off mode), and count with the apparent density of the particle that sees them (eq. 2), so a porous
bed against a wall rests at hydrostatic pressure. ``water.wall_pressure``: "mirror" (P_w = P_i + offset,
pairwise) is the default; "extrapolated" (Adami, Hu & Adams 2012 eq. 27, lagged one step) carries the
field's slope along a wall but runs the dam-break front ahead of Martin & Moyce (1952).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.kernels import guard
from warp_sphdem.kernels import neighbors as nbk
from warp_sphdem.kernels.solvers.isph import corrector as corr
from warp_sphdem.kernels.solvers.isph import ppe as ppek
from warp_sphdem.kernels.solvers.isph import predictor as pred
from warp_sphdem.kernels.solvers.isph.kernel import SphParams
from warp_sphdem.model import water_particle_mass
from warp_sphdem.neighbors import NeighborGrid
from warp_sphdem.solvers.base import Solver, list_peak, warn_count
from warp_sphdem.solvers.isph_ppe import PpeSystem
from warp_sphdem.solvers.isph_walls import WALL_LAYERS, boundary_particles
from warp_sphdem.state import Particles

__all__ = ["IsphSolver", "lattice_kernel_sum", "sph_params", "KERNEL_RADIUS_FACTOR", "DT_LIMIT_FACTOR"]

KERNEL_RADIUS_FACTOR = 2.4  # kernel support radius / initial spacing d (paper section 3.2)
DT_LIMIT_FACTOR = 2.0  # dt_limit = 2 x dt_suggested (CFL up to 2 time.cfl, viscous up to 2 time.viscous_number)
CORRECTION_DET_MIN = 0.05  # det B_i below which grad P stays uncorrected (a half support has det ~ 0.5)


def lattice_kernel_sum(h: float, d: float) -> float:
    """sum_j W(|x_j|, h) over a cubic lattice of spacing d including the origin (1/m^3)."""
    n = int(math.ceil(2.0 * h / d)) + 1
    a = np.arange(-n, n + 1) * d
    gx, gy, gz = np.meshgrid(a, a, a, indexing="ij")
    q = np.sqrt(gx ** 2 + gy ** 2 + gz ** 2).ravel() / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return float(w.sum() / (math.pi * h ** 3))


def sph_params(scene, n_fluid: int, gravity) -> SphParams:
    """The constants of the water phase that every stage reads (``kernels.solvers.isph.kernel.SphParams``)."""
    w = scene.water
    d = float(w.spacing)
    h = 0.5 * KERNEL_RADIUS_FACTOR * d
    radius = KERNEL_RADIUS_FACTOR * d
    prm = SphParams()
    prm.n_fluid = n_fluid
    prm.h = h
    prm.radius = radius
    prm.eta2 = 1.0e-4 * (0.5 * radius) ** 2
    prm.rho_f = float(w.density)
    prm.density_scale = 1.0 / (d ** 3 * lattice_kernel_sum(h, d))
    prm.wall_mass = float(w.density) * d ** 3
    # the regions' clear-water mass to the bit (so that its rows' scale m_i / mass_ref is exactly 1), and the
    # same on every rank of a run, as the scaled system's symmetry across ranks requires
    prm.mass_ref = float(water_particle_mass(float(w.density), 0.5 * d))
    prm.nu_w = float(w.kinematic_viscosity)
    prm.smagorinsky = float(w.smagorinsky)
    prm.delta = d
    prm.turbulence = 1 if scene.modules.turbulence else 0
    prm.fs_threshold = float(w.free_surface_threshold)
    prm.relaxation = float(w.relaxation)
    prm.gradient_correction = 1 if w.gradient_correction else 0
    prm.correction_det_min = CORRECTION_DET_MIN
    prm.gravity = gravity
    return prm


class IsphSolver(Solver):
    """Water phase solver; see the module docstring. ``IsphSolver(model, state, control)``;
    ``multigrid_cycle`` forces the multigrid's cycle where the PPE uses it (tests; None: by device and size)."""

    def __init__(self, model, state, control, *, multigrid_cycle: str | None = None, log=print):
        self.log = log
        self.p = p = Particles(model.water, state.water)
        self.scene = sc = model.scene
        self.boundary = model.boundary
        self.outlet_open = control.outlet_open
        self.gravity = model.gravity
        w = sc.water
        self.device = dev = p.device
        self.d = d = float(w.spacing)
        self.h = 0.5 * KERNEL_RADIUS_FACTOR * d
        self.radius = KERNEL_RADIUS_FACTOR * d
        self.n = p.count
        self._pack_particles(model)
        self.prm = sph_params(sc, self.n, model.gravity)
        self.wall_gap = 0.1 * d  # the corrector's no-penetration safeguard (corrector.keep_inside), m
        self._allocate_stages()
        self._allocate_order(int(w.neighbor_capacity))
        self.ppe = PpeSystem(w, self.n, self.grid, dev, self.nl_capacity, multigrid_cycle=multigrid_cycle)
        self.preconditioner = self.ppe.preconditioner
        self.extrapolate_walls = w.wall_pressure == "extrapolated"
        self.h_water = self._water_height()
        self._graph = None
        self._graph_dt = None
        self.use_graph = dev.is_cuda

    def _pack_particles(self, model):
        """The packed arrays of water (first ``n`` rows) and fixed wall/dummy particles, and their grid."""
        n, d, dev = self.n, self.d, self.device
        xw, nw, self.cover = boundary_particles(model, d, n)  # cover: switched off when the outlet opens
        self.n_wall = nw_count = len(xw)
        self.total = tot = n + nw_count
        xa = np.zeros((max(tot, 1), 3), np.float32)
        xa[:n] = self.p.x.numpy()[:n]
        xa[n:tot] = xw
        self.x_all = wp.array(xa, dtype=wp.vec3, device=dev)
        self.active_all = wp.array(np.concatenate([np.ones(n, np.int32), np.ones(nw_count, np.int32)])
                                   if tot else np.zeros(1, np.int32), dtype=wp.int32, device=dev)
        self.wall_normal = wp.array(nw if nw_count else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=dev)
        dom = self.scene.domain
        pad = (WALL_LAYERS + 1) * d
        self.grid = NeighborGrid(np.asarray(dom.lo) - pad, np.asarray(dom.hi) + pad, self.radius, max(tot, 1),
                                 device=dev)

    def _allocate_stages(self):
        """Per-step arrays of the predictor and the PPE stage."""
        m, dev = max(self.n, 1), self.device
        self.v_star = wp.zeros(m, dtype=wp.vec3, device=dev)
        self.dirichlet = wp.ones(m, dtype=wp.int32, device=dev)
        self.fs_count = wp.zeros(1, dtype=wp.int32, device=dev)
        self.pin = wp.zeros(1, dtype=wp.int32, device=dev)
        self.have_p = wp.zeros(1, dtype=wp.int32, device=dev)
        self.wall_mode = wp.zeros(1, dtype=wp.int32, device=dev)
        self.wall_p = wp.zeros(max(self.n_wall, 1), dtype=float, device=dev)

    def _allocate_order(self, capacity: int):
        """The water in cell order (rank), every step: the neighbour list's rows and the PPE's. The list
        (``kernels.neighbors.build_neighbor_list``) lets the predictor, the PPE assembly and the corrector
        walk ~57 listed neighbours instead of the ~370 candidates of 27 cells."""
        m, t, dev = max(self.n, 1), max(self.total, 1), self.device
        self.slot_flag = wp.zeros(t, dtype=wp.int32, device=dev)
        self.slot_rank = wp.zeros(t, dtype=wp.int32, device=dev)
        self.rank_of = wp.zeros(m, dtype=wp.int32, device=dev)
        self.perm = wp.array(np.arange(m, dtype=np.int32), dtype=wp.int32, device=dev)
        # water.neighbor_capacity: 2.4 d holds 57 particles of the initial lattice, itself included; the ELL
        # rows store at most one fewer off-diagonals
        self.nl_capacity = capacity
        nl = nbk.NeighborList()
        nl.nbr = wp.zeros((capacity, m), dtype=wp.int32, device=dev)
        nl.count = wp.zeros(m, dtype=wp.int32, device=dev)
        nl.row_of_slot = self.slot_rank
        self.nl = nl
        self.nl_overflow = wp.zeros(2, dtype=wp.int32, device=dev)

    # ---- time step ------------------------------------------------------------------------------------
    def _water_height(self) -> float:
        if self.n == 0:
            return self.d
        z = self.p.x.numpy()[: self.n, 2][self.p.active.numpy()[: self.n] != 0]
        return float(z.max() - z.min()) + self.d if len(z) else self.d

    def velocity_scale(self) -> float:
        t = self.scene.time
        if t.max_velocity > 0:
            return float(t.max_velocity)
        g = float(np.linalg.norm(np.asarray(self.gravity, dtype=np.float64)))
        return max(math.sqrt(2.0 * g * self.h_water), 1e-6)

    def _limits(self):
        t = self.scene.time
        nu = self.scene.water.kinematic_viscosity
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
            wp.launch(guard.outlet_cover, dim=c1 - c0, inputs=[self.outlet_open, c0, self.active_all],
                      device=self.device)
        self.grid.build(self.x_all, self.active_all, self.total)
        g = self.grid.view
        self._launch(ppek.fluid_flags, [g, self.prm.n_fluid, self.slot_flag])
        wp.utils.array_scan(self.slot_flag, self.slot_rank, inclusive=False)
        self._launch(ppek.fluid_ranks, [g, self.prm.n_fluid, self.slot_rank, self.rank_of, self.perm])
        self._launch(nbk.build_neighbor_list, [g, self.x_all, self.prm.n_fluid, self.radius, self.nl,
                                               warn_count(self.nl_capacity), self.nl_overflow])

    def stage_predictor(self, dt: float):
        p, f, g = self.p, self.p.fields, self.grid.view
        wp.launch(pred.reset_surface_counters, dim=1, inputs=[self.fs_count, self.pin], device=self.device)
        self._launch(pred.density_and_surface, [g, self.nl, self.prm, self.x_all, p.active, p.mass, f["porosity"], p.v,
                                                f["density"], f["free_surface"], f["nu_t"], self.fs_count, self.pin])
        self._launch(pred.predict_velocity, [g, self.nl, self.prm, self.x_all, p.active, p.mass, f["porosity"],
                                             f["resistance"], p.v, f["density"], f["nu_t"], float(dt), self.v_star])

    def stage_ppe(self, dt: float, solve=None):
        """Dirichlet rows; wall pressures (Adami et al. 2012 eq. 27) from the last solved P, taken before the
        assembly zeroes the Dirichlet rows; b and K (eq. 19) in one walk over the list; CG. ``solve``
        replaces ``PpeSystem.solve`` (same arguments): the solve across MPI ranks."""
        p, f, g = self.p, self.p.fields, self.grid.view
        wp.launch(ppek.mark_dirichlet, dim=self.n, inputs=[self.prm, p.active, f["free_surface"], self.fs_count,
                                                           self.pin, self.dirichlet], device=self.device)
        wp.launch(ppek.set_wall_mode, dim=1, inputs=[self.have_p, int(self.extrapolate_walls), self.wall_mode],
                  device=self.device)
        if self.n_wall > 0 and self.extrapolate_walls:
            self._launch(ppek.wall_pressure_extrapolate, [g, self.prm, self.x_all, self.wall_normal, p.active,
                                                          f["porosity"], f["pressure"], f["free_surface"],
                                                          self.v_star, float(dt), self.wall_p])
        self._launch(ppek.ppe_assemble, [g, self.nl, self.prm, self.x_all, self.wall_normal, p.mass, f["porosity"],
                                         f["density"], self.v_star, float(dt), self.dirichlet, self.have_p,
                                         self.wall_mode, self.wall_p, f["pressure"], self.rank_of,
                                         *self.ppe.assembly_outputs])
        (solve or self.ppe.solve)(self.slot_flag, self.slot_rank, self.perm, self.dirichlet, f["pressure"])
        wp.launch(ppek.mark_pressure_known, dim=1, inputs=[self.have_p], device=self.device)

    def stage_corrector(self, dt: float):
        p, f, g = self.p, self.p.fields, self.grid.view
        self._launch(corr.correct_and_move, [g, self.nl, self.prm, self.x_all, self.wall_normal, p.active, p.mass,
                                             f["porosity"], f["density"], f["pressure"], f["free_surface"], self.v_star,
                                             self.wall_mode, self.wall_p, float(dt), self.boundary,
                                             self.wall_gap, p.v, p.x])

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
                    self.log(f"warning: ISPH step not graph-captured ({e}); running eagerly")
                    self.use_graph = False
                    self._graph = None
                    self._step_body(dt)
                    return
            wp.capture_launch(self._graph)
            return
        self._step_body(dt)

    def dense_operator(self):
        """(K, b) of the last assembled PPE in particle order as float64 numpy arrays (tests, small n)."""
        return self.ppe.dense_operator(self.perm)

    # ---- reporting --------------------------------------------------------------------------------------
    def check(self, step: int):
        """Raise :class:`~warp_sphdem.solvers.dem.ContactOverflow` if a neighbour-list build found more particles
        within the kernel radius than ``water.neighbor_capacity`` entries (host sync; the simulation calls it
        with the guard's check)."""
        from warp_sphdem.solvers.dem import ContactOverflow

        ov = self.nl_overflow.numpy()
        if ov[0]:
            raise ContactOverflow(
                f"{self.scene.scene.name}: water.neighbor_capacity: {self.nl_capacity} neighbour-list "
                f"entries overflowed (a water particle had {int(ov[1])} particles within the kernel radius, "
                f"by step {step}); allowed: 16 .. 512, set at least {int(ov[1])}")

    def list_fill(self) -> tuple[int, int]:
        """(longest list of any build, ``water.neighbor_capacity``): the run's near-capacity warning (host)."""
        return list_peak(int(self.nl.count.numpy().max()) if self.prm.n_fluid else 0, self.nl_overflow,
                         self.nl_capacity)

    def stats(self) -> dict:
        return {"ppe_mode": "ell", "ppe_preconditioner": self.preconditioner, "wall_particles": self.n_wall,
                **self.ppe.stats()}

    def reset_stats(self):
        self.ppe.reset_stats()

    def state_arrays(self) -> dict:
        return {"cg_stats_i": self.ppe.stats_i, "cg_stats_f": self.ppe.stats_f, "pressure_known": self.have_p}

    def device_bytes(self) -> int:
        arrs = [self.x_all, self.active_all, self.wall_normal, self.v_star, self.dirichlet, self.fs_count, self.pin,
                self.have_p, self.wall_mode, self.wall_p, self.slot_flag, self.slot_rank, self.rank_of, self.perm,
                self.nl.nbr, self.nl.count, self.nl_overflow]
        return sum(int(a.capacity) for a in arrs) + int(self.grid.bytes) + self.ppe.device_bytes()
