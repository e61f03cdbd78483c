"""Groundwater supply (scene table ``water.supply``; device code :mod:`warp_sphdem.kernels.solvers.supply`).

In the scene's box the groundwater drains through the outlet and the water table falls. Around a real
broken sewer, and in the model tests the paper's section 5 follows, water keeps coming: from the aquifer
around the pipe, or the repeated supply of the tests (Kuwano group, Proc. 18th ICSMGE Paris 2013, TC204:
a 300 x 200 x 50 mm chamber, about 100 cc a cycle until the cavity reached the surface; Sato & Kuwano
2009, Seisan Kenkyu 61(4): inflow and outflow through the breakage).

Along side walls (``walls``): a constant head. In strips of ``width`` along them, every site of a lattice
up to ``level`` that has run dry gets a water particle back. The sites lie at the pore water's own spacing
d / porosity^(1/3) (the water regions' median), offset half a spacing from the walls and the floor.
``region = "box"``: the groundwater rising and falling through the breakage: sites over the whole
footprint on a cubic lattice at the clear-water spacing d (a flooded cavity refills to rho_f), each site's
porosity from the grains (a dry bed refills to eps rho_f); ``rise`` lets the level climb from the floor in
each on-window, ``close_outlet`` shuts the outlet while the supply is on. Neighbouring sites would each pass
the density test without the others and overfill together, so they take turns: eight colours by the
parities of their lattice indices, one a step, sites of one colour two spacings apart.

A site gets a particle when the apparent density there, the particle counted, stays within the rest density
of the pores (the predictor's own test) and no water particle lies within ``SITE_FREE_RADIUS`` spacings:
drained water is replaced, standing water left alone, and a particle placed above a lower water table seeps
down as rain would. The particles are those that left through the outlet and, with ``reserve`` (m^3), a
reserve of inactive particles made at set-up after the regions' (``PhaseModel.reserve``), each with the
median mass of the fitted pore water: the particle count and the water's total mass stay fixed. Runs once
per outer step after the outlet retires particles, on the ISPH grid of that step.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import supply as sk
from warp_sphdem.state import Particles

__all__ = ["WaterSupply", "SITE_FREE_RADIUS", "SITE_FILL_MAX"]

# x the site spacing: a water particle nearer than this occupies the site. The water does not sit on the
# sites' lattice (the nearest particle of a saturated pore lattice lies about 0.4 spacings from a random
# point), so half a spacing would block most sites of a drained strip and the supply fall behind the outflow
SITE_FREE_RADIUS = 0.35
# a particle is placed where the density with it counted stays within the rest density of the pores
# (kernels.solvers.supply): the strips refill to the saturated bed's packing, not beyond
SITE_FILL_MAX = 1.0


def box_sites(domain, level: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """``region = "box"``: (n, 3) float32 sites (m) on a cubic lattice of ``spacing`` over the whole footprint
    up to ``level``, and their int32 colours (0-7, the lattice indices' parities): sites of one colour are
    two spacings apart, and the colours take turns, one a step."""
    lo, hi = np.asarray(domain.lo, float), np.asarray(domain.hi, float)
    s = spacing
    axes = [np.arange(lo[a] + 0.5 * s, hi[a] - 0.25 * s, s) for a in (0, 1)]
    axes.append(np.arange(lo[2] + 0.5 * s, lo[2] + level + 1e-9, s))
    idx = np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij")
    pts = np.stack([axes[a][idx[a].ravel()] for a in range(3)], axis=1)
    colour = (idx[0] % 2 + 2 * (idx[1] % 2) + 4 * (idx[2] % 2)).ravel()
    return pts.astype(np.float32), colour.astype(np.int32)


def supply_sites(domain, supply, spacing: float) -> np.ndarray:
    """(n, 3) float32 site positions (m) of the strips along ``supply.walls``, up to ``supply.level``."""
    lo, hi = np.asarray(domain.lo, float), np.asarray(domain.hi, float)
    width = supply.width if supply.width > 0.0 else 2.0 * spacing
    s = spacing
    zs = np.arange(lo[2] + 0.5 * s, lo[2] + supply.level + 1e-9, s)
    out = []
    for w in supply.walls:
        a = "xy".index(w[0])
        b = 1 - a
        # across the strip from its own wall, along the wall centred on it: the same sites at either wall
        depth = np.arange(0.5 * s, width, s)
        across = lo[a] + depth if w[1] == "-" else hi[a] - depth
        n_along = max(1, int(np.floor((hi[b] - lo[b]) / s)))
        along = 0.5 * (lo[b] + hi[b]) + (np.arange(n_along) - 0.5 * (n_along - 1)) * s
        A, B, Z = np.meshgrid(across, along, zs, indexing="ij")
        pts = np.zeros((A.size, 3))
        pts[:, a], pts[:, b], pts[:, 2] = A.ravel(), B.ravel(), Z.ravel()
        out.append(pts)
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    # corners of two strips: one site only
    if len(supply.walls) > 1 and len(pts):
        _, first = np.unique(np.round(pts / (0.25 * s)).astype(np.int64), axis=0, return_index=True)
        pts = pts[np.sort(first)]
    return pts.astype(np.float32)


def lattice_spacing(spacing: float, nominal_porosity: np.ndarray) -> float:
    """The water regions' own lattice spacing (m), d / porosity^(1/3), the median over their particles'
    nominal porosities (the model's, not the state's, so that a resumed run lays out the same sites)."""
    d = float(spacing)
    nom = nominal_porosity
    return float(np.median(d / nom ** (1.0 / 3.0))) if len(nom) else d


class WaterSupply:
    """``WaterSupply(model, state, control, dt, water_solver, coupling)``: the sites and device buffers;
    :meth:`step` launches the fixed sequence."""

    def __init__(self, model, state, control, dt: float, water_solver, coupling=None):
        sc = model.scene
        su = sc.water.supply
        self.water = water = water_solver
        self.pw = pw = Particles(model.water, state.water)
        self.ps = Particles(model.soil, state.soil) if model.soil is not None else None
        self.step_dev = state.step
        self.outlet_open = control.outlet_open
        self.boundary = model.boundary
        self.device = dev = pw.device
        n = pw.count
        self.n_reserve = nr = model.water.reserve
        nb = n - nr  # the regions' particles; the reserve follows them
        self.nb = nb
        self.coupling = coupling
        if su.region == "box":
            # clear-water spacing d: the cavity refills to the rest density rho_f; in the soil the density
            # test stops at eps rho_f with eps from the grains, and the colours keep neighbouring sites from
            # filling in the same step on one another's count
            self.spacing = float(sc.water.spacing)
            self.sites, colour = box_sites(sc.domain, su.level, self.spacing)
        else:
            self.spacing = lattice_spacing(sc.water.spacing, model.water.porosity[:nb])
            self.sites = supply_sites(sc.domain, su, self.spacing)
            colour = np.zeros(len(self.sites), np.int32)
        mass = pw.mass.numpy()
        m = mass[:nb].astype(np.float64)
        if nr:
            # the reserve carries the typical mass of the pore water it joins (the fitted masses' median)
            mass[nb:n] = np.float32(np.median(m)) if nb else mass[nb:n]
            pw.mass.assign(mass)
        self.count = pw.fields["supply_count"]
        prm = sk.SupplyParams()
        prm.dt = float(dt)
        prm.start, prm.period, prm.duration = float(su.start), float(su.period), float(su.duration)
        prm.r_free = SITE_FREE_RADIUS * self.spacing
        prm.fill_max = SITE_FILL_MAX
        prm.h = float(water.h)
        prm.density_scale = float(water.prm.density_scale)
        prm.wall_mass = float(water.prm.wall_mass)
        prm.rho_f = float(sc.water.density)
        prm.m_ref = float(sc.water.density) * float(sc.water.spacing) ** 3
        prm.n_fluid = int(n)
        prm.level, prm.rise = float(su.level), float(su.rise)
        prm.z_floor = float(sc.domain.lo[2])
        prm.open_time = float(sc.domain.outlet.open_time)
        prm.close_outlet = 1 if su.close_outlet else 0
        prm.colours = 8 if su.region == "box" else 1
        prm.eps_from_soil = 1 if (su.region == "box" and coupling is not None) else 0
        prm.eps_min = float(sc.coupling.porosity_min)
        self.prm = prm
        self.after_load(0)
        self.sites_dev = wp.array(self.sites if len(self.sites) else np.zeros((1, 3), np.float32), dtype=wp.vec3,
                                  device=dev)
        ns = max(len(self.sites), 1)
        self.colour = wp.array(colour if len(colour) else np.zeros(1, np.int32), dtype=wp.int32, device=dev)
        self.eps_site = wp.ones(ns, dtype=float, device=dev)
        self.pool = wp.zeros(max(n, 1), dtype=wp.int32, device=dev)
        self.counters = wp.zeros(2, dtype=wp.int32, device=dev)

    def after_load(self, step: int):
        """The placed particle's reference mass from the masses as they are now (fitted at set-up, or those of
        a checkpoint just restored, which were fitted to the bed of the run's own start); the outlet as the
        gate left it at the restored step."""
        if self.nb:
            self.prm.m_ref = float(np.median(self.pw.mass.numpy()[: self.nb]))
        prm = self.prm
        t = step * prm.dt
        if prm.close_outlet and t >= prm.open_time and self.on(t):
            self.outlet_open.assign(np.array([0], dtype=np.int32))

    def on(self, t: float) -> bool:
        """Host copy of ``kernels.solvers.supply.supply_on``."""
        prm = self.prm
        if t < prm.start:
            return False
        return (t - prm.start) % prm.period < prm.duration if prm.period > 0.0 else True

    def gate(self):
        """After the step counter advanced, before the retirement: the outlet shut while the supply is on."""
        if self.prm.close_outlet:
            wp.launch(sk.supply_gate, dim=1, inputs=[self.prm, self.step_dev, self.outlet_open],
                      device=self.device)

    def step(self):
        """After the outlet retired particles: refill the dry sites (device work only)."""
        if not len(self.sites):
            return
        w, pw, dev = self.water, self.pw, self.device
        wp.launch(sk.supply_reset, dim=1, inputs=[self.counters], device=dev)
        wp.launch(sk.supply_pool, dim=pw.count, inputs=[self.prm, self.step_dev, pw.active, self.pool, self.counters],
                  device=dev)
        c = self.coupling
        if self.prm.eps_from_soil:
            ps = self.ps
            wp.launch(sk.site_porosity, dim=len(self.sites),
                      inputs=[c.soil_grid.view, self.boundary, ps.x, ps.v, ps.radius, self.prm, self.step_dev,
                              self.sites_dev, self.colour, self.counters, float(c.h), self.eps_site], device=dev)
        wp.launch(sk.supply_fill, dim=len(self.sites),
                  inputs=[w.grid.view, self.prm, self.step_dev, self.sites_dev, self.colour, self.eps_site, w.x_all,
                          pw.active, pw.mass, pw.fields["density"], pw.fields["porosity"], self.pool, self.counters,
                          pw.x, pw.v, pw.fields["pressure"], self.count], device=dev)

    def device_bytes(self) -> int:
        return int(self.sites_dev.capacity + self.colour.capacity + self.eps_site.capacity + self.pool.capacity
                   + self.counters.capacity)
