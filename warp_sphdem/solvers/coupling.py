"""SPH-DEM coupling solver: the interaction-force model of the paper (section 2, 3.1, 3.4) between the ISPH
water and the DEM soil (device code in :mod:`warp_sphdem.kernels.solvers.coupling`, drag law in
:mod:`warp_sphdem.kernels.solvers.closures`).

One outer step of ``dt`` (device work only, fixed launch sequence, no allocation):

1. two :class:`~warp_sphdem.neighbors.NeighborGrid` of its own, over the soil and over the water, cell =
   the SPH support 2.4 d (the DEM's grid has contact-sized cells, the ISPH's also holds wall particles);
2. porosity eps = 1 - sum_i V_s,i W and solid velocity at each water particle (kernel sums); the apparent
   density eps rho_f, C_r(eps) (eq. 3) and the porous PPE (eq. 2, 19) are then the ISPH's;
3. at each grain: the interpolated intrinsic fluid velocity, porosity and pressure gradient; drag (eq.
   21, Ergun eq. 5-6 / Wen-Yu eq. 8-10) and buoyancy -grad P V_s (eq. 20); saturation from the water;
4. the drag's reaction on the water (the resistance gamma of eq. 16), exactly opposite in sum;
5. soil ``external_force`` = drag + buoyancy; ``water.step(dt)``, then ``substeps`` DEM steps.

Drag, buoyancy and saturation are evaluated once per SPH step and held over the DEM sub-steps; gamma^n is
explicit as eq. 16 has it, and the buoyancy uses the previous solve's pressure. Time step: the fluid's
relaxation rate eps K / C_r and a grain's rho_f eps K / ((1 - eps) rho_s), with the linear Ergun K at
``coupling.porosity_min`` for the smallest grain, stay below 1 / dt (``dt_limit``; ``dt_suggested`` is
half of it). Where the speed-dependent terms exceed it (a fast jet into the outlet) the kernel caps the
drag at the value that relaxes v_r in one step, equal and opposite on both phases.

Set-up refits the pore water's masses to the bed (``_initial_pore_water``): the builder's lattice is
uniform at a region's nominal porosity, a packed bed is not (more pore space next to walls), and water
read below eps rho_f there would be taken for a free surface inside the bed.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import coupling as ck
from warp_sphdem.neighbors import NeighborGrid
from warp_sphdem.scene.config import SceneError
from warp_sphdem.solvers.base import Solver
from warp_sphdem.solvers.closures import ergun_per_solid, inertial_coefficient

__all__ = ["CouplingSolver", "SATURATION_SHEPARD_RANGE"]

# Shepard sum of the water around a grain below which it is dry and above which it is submerged (1/2 on
# the free surface): the saturated cohesion switches on over about one kernel radius around the water table
SATURATION_SHEPARD_RANGE = (0.25, 0.75)


class CouplingSolver(Solver):
    """Owns the order of the coupled step (see the module docstring):
    ``CouplingSolver(model, state, control, soil_solver, water_solver)``."""

    def __init__(self, model, state, control, soil_solver, water_solver):
        if soil_solver is None or water_solver is None or "dem" not in model.parts:
            raise SceneError(f"{model.scene.scene.name}: modules.coupling: needs DEM soil and SPH water particles")
        self.scene = sc = model.scene
        self.boundary = model.boundary
        self.soil = soil_solver
        self.water = water_solver
        self.ps, self.pw = ps, pw = soil_solver.p, water_solver.p
        self.device = dev = ps.device
        self.h = float(water_solver.h)
        self.support = 2.0 * self.h
        cp = sc.coupling

        dom = sc.domain
        pad = 3.0 * self.support
        lo, hi = np.asarray(dom.lo) - pad, np.asarray(dom.hi) + pad
        self.soil_grid = NeighborGrid(lo, hi, self.support, max(ps.count, 1), device=dev)
        self.water_grid = NeighborGrid(lo, hi, self.support, max(pw.count, 1), device=dev)

        self.solid_velocity = pw.fields["solid_velocity"]
        self.force_on_fluid = pw.fields["force_on_fluid"]
        self.drag = ps.fields["drag"]
        self.buoyancy = ps.fields["buoyancy"]
        self.shepard = ps.fields["water_shepard"]
        self.eps_s = ps.fields["fluid_porosity"]
        self.u_s = ps.fields["fluid_velocity"]

        prm = ck.DragParams()
        prm.rho_f = float(sc.water.density)
        prm.nu = float(sc.water.kinematic_viscosity)
        prm.alpha_c = float(cp.ergun_alpha)
        prm.beta_c = float(cp.ergun_beta)
        prm.eps_switch = float(cp.wen_yu_switch)
        prm.eps_min = float(cp.porosity_min)
        prm.h = self.h
        prm.sat_lo, prm.sat_hi = SATURATION_SHEPARD_RANGE
        prm.dt = 0.0  # set per step; 0 at set-up: no cap
        self.prm = prm
        self.eps_min = float(cp.porosity_min)
        r = ps.radius.numpy()[: ps.count] if ps.count else np.array([0.5 * sc.soil.diameter])
        self.d_min = float(2.0 * r.min())
        self.rates = self._rates()
        wm = model.water
        self.nominal_porosity = wm.porosity[: wm.count - wm.reserve]  # the regions' particles, not the reserve
        self.update_porosity()
        if self.pw.count and self.ps.count:
            self._initial_pore_water()
            self.update_porosity()

    def _initial_pore_water(self):
        """Water particles of a porous region (nominal porosity < 1) carry the pore water of their lattice
        cell: m_j = eps_j rho_f V_cell with eps_j the kernel porosity at set-up, i.e. m_j x eps_j / eps_region.

        Within ~d of a wall a packing holds up to twice the bulk pore space; with the nominal mass the water
        there reads rho / (eps rho_f) well below 1, which the number-density criterion takes for a free
        surface: P = 0 rows along every wall inside the saturated bed, a pressure sink that drives flow into
        the walls. The fitted masses travel with a checkpoint (``state_arrays``), since the bed they were
        fitted to (after any pre-settle) moves."""
        sc = self.scene
        nom = self.nominal_porosity
        n = len(nom)  # the reserve of the supply follows: inactive, not fitted
        if not np.any(nom < 1.0):
            return
        eps = self.pw.fields["porosity"].numpy()[:n].astype(np.float64)
        m = self.pw.mass.numpy()[:n].astype(np.float64)
        porous = nom < 1.0
        m[porous] *= eps[porous] / nom[porous]
        full = self.pw.mass.numpy()
        full[:n] = m.astype(np.float32)
        self.pw.mass.assign(full)
        # then at rest density: the kernel sum of the porous lattice (spacing d / eps^(1/3), kernel of d)
        # reads a few % above eps rho_f, more next to walls, which eq. 19's relaxation would push out through
        # the water table as spurious seepage. Only an excess is removed (a cut support at the free surface
        # or the open outlet reads low, as in kernels.solvers.isph.ppe.density_error); a few Jacobi passes, since the sum
        # depends on the neighbours' masses.
        rho_f = float(sc.water.density)
        for _ in range(3):
            self.water.stage_neighbors()
            self.water.stage_predictor(0.0)
            rho = self.pw.fields["density"].numpy()[:n].astype(np.float64)
            fac = np.minimum(1.0, eps * rho_f / np.maximum(rho, 1e-30))
            m[porous] *= fac[porous]
            full[:n] = m.astype(np.float32)
            self.pw.mass.assign(full)

    # ---- time step ------------------------------------------------------------------------------------
    def _rates(self):
        """Relaxation rates (1/s) of v_r by the linear Ergun drag at the porosity floor, smallest grain: the
        water's and a grain's (the device's law, in float64 on the run's device)."""
        sc = self.scene
        e = self.eps_min
        a_s, _ = ergun_per_solid(e, nu=sc.water.kinematic_viscosity, d=self.d_min, alpha_c=sc.coupling.ergun_alpha,
                                 beta_c=sc.coupling.ergun_beta, device=self.device)
        k = (1.0 - e) * float(a_s) * e  # linear Ergun K (1/s)
        c_r = float(inertial_coefficient(e, device=self.device))
        fluid = e * k / c_r
        grain = sc.water.density * e * k / ((1.0 - e) * sc.soil.density)
        return fluid, grain

    def dt_limit(self) -> float:
        fluid, grain = self.rates
        rate = max(fluid, grain)
        return 1.0 / rate if rate > 0 else float("inf")

    def dt_suggested(self) -> float:
        return 0.5 * self.dt_limit()

    def limit_reason(self) -> str:
        fluid, grain = self.rates
        who = "water" if fluid >= grain else "grain"
        return (f"explicit drag: dt <= 1 / ({who} relaxation rate {max(fluid, grain):.3g} 1/s) with the linear "
                f"Ergun term at coupling.porosity_min = {self.eps_min:g}, d = {self.d_min:.3g} m")

    # ---- the step ---------------------------------------------------------------------------------------
    def build_grids(self):
        ps, pw = self.ps, self.pw
        self.soil_grid.build(ps.x, ps.active, ps.count)
        self.water_grid.build(pw.x, pw.active, pw.count)

    def launch_porosity(self):
        ps, pw = self.ps, self.pw
        wp.launch(ck.porosity_at_fluid, dim=pw.count,
                  inputs=[self.soil_grid.view, self.boundary, ps.x, ps.v, ps.radius, pw.x, pw.active, self.h,
                          self.eps_min, pw.fields["porosity"], self.solid_velocity], device=self.device)

    def launch_interaction(self):
        ps, pw = self.ps, self.pw
        wp.launch(ck.fluid_at_soil, dim=ps.count,
                  inputs=[self.water_grid.view, pw.x, pw.v, pw.fields["pressure"], pw.mass, pw.fields["porosity"],
                          pw.active, ps.x, ps.v, ps.radius, ps.mass, ps.active, ps.fixed, self.prm, self.drag,
                          self.buoyancy,
                          self.shepard, ps.saturation, self.eps_s, self.u_s], device=self.device)
        wp.launch(ck.reaction_on_fluid, dim=pw.count,
                  inputs=[self.soil_grid.view, ps.x, self.drag, self.shepard, ps.active, pw.x, pw.mass,
                          pw.fields["porosity"], pw.active, self.prm.rho_f, self.h, self.force_on_fluid,
                          pw.fields["resistance"]], device=self.device)
        wp.launch(ck.add_external_force, dim=ps.count, inputs=[self.drag, self.buoyancy, self.soil.external_force],
                  device=self.device)

    def update_porosity(self):
        """Grids, porosity and interaction forces from the current state (also used at set-up and after a
        checkpoint load, so frames and metrics at t = 0 see the porosity)."""
        if self.ps.count == 0 or self.pw.count == 0:
            return
        self.build_grids()
        self.launch_porosity()
        self.launch_interaction()

    def step(self, dt: float, substeps: int = 1):
        self.prm.dt = float(dt)
        self.update_porosity()
        # in sequence on one stream: the DEM sub-steps' wp.capture_if pauses a graph capture, which work on a
        # second stream would leave unjoined
        self.water.step(dt)
        self.soil.substeps(dt, substeps)

    def after_load(self, step: int):
        self.update_porosity()

    # ---- reporting --------------------------------------------------------------------------------------
    def stats(self) -> dict:
        ps, pw = self.ps, self.pw
        if ps.count == 0 or pw.count == 0:
            return {}
        lw = pw.active.numpy()[: pw.count] != 0
        ls = ps.active.numpy()[: ps.count] != 0
        eps = pw.fields["porosity"].numpy()[: pw.count][lw]
        sat = ps.saturation.numpy()[: ps.count][ls]
        # all rows: a particle retired after the forces were computed still holds its share of them
        fd = self.drag.numpy()[: ps.count].astype(np.float64)
        ff = self.force_on_fluid.numpy()[: pw.count].astype(np.float64)
        scale = float(np.abs(fd).sum()) or 1.0
        return {
            "porosity_min": float(eps.min()) if eps.size else None,
            "porosity_mean": float(eps.mean()) if eps.size else None,
            "saturated_fraction": float((sat > 0.5).mean()) if sat.size else None,
            "drag_max_n": float(np.linalg.norm(fd, axis=1).max()) if fd.size else 0.0,
            # action and reaction: |sum F_soil + sum F_fluid| / sum |F_soil|
            "momentum_imbalance_rel": float(np.linalg.norm(fd.sum(0) + ff.sum(0)) / scale),
        }

    def state_arrays(self) -> dict:
        # every coupling quantity is recomputed from the phases' state at the start of a step; the pore
        # water masses were fitted at set-up to the (possibly pre-settled) bed, so they travel with a
        # checkpoint rather than being refitted to a bed that has since moved
        return {"water_mass": self.pw.mass}

    def device_bytes(self) -> int:
        return int(self.soil_grid.bytes + self.water_grid.bytes)
