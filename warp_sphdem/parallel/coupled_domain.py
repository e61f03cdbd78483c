"""Soil and water coupled across ranks: both phases split by the same slab edges.

The edges split the active particles of both phases together into equal counts. Each phase's halo is the
wider of the two phases' own (:mod:`.dem_domain`, :mod:`.water_domain`) plus twice the coupling's kernel
radius h: the force on an owned grain reads the water within h, whose porosity reads the grains within h of
it, and the porous resistance of a water particle reads the drag of the grains within h, which reads the
water within h of them. One outer step: both phases' migration and ghost exchange, the coupling's porosity
and interaction forces on what the rank holds, the water step with its PPE across ranks, the DEM sub-steps;
as on one rank (:meth:`warp_sphdem.solvers.coupling.CouplingSolver.step`).
"""

from __future__ import annotations

import numpy as np

from warp_sphdem.parallel.comm import communicator, transport
from warp_sphdem.parallel.dem_domain import DemDomain, reduce_flags
from warp_sphdem.parallel.slabs import SlabDriver, equal_count_edges
from warp_sphdem.parallel.water_domain import WaterDomain

__all__ = ["CoupledDomain"]


class CoupledDomain(SlabDriver):
    def __init__(self, sim):
        self.comm = communicator()
        self.size = self.comm.Get_size()
        self.sim = sim
        self.coupling = sim.solvers["coupling"]
        soil, water = sim.solvers["soil"], sim.solvers["water"]
        reach = max(2.0 * float(soil.cell_size), 3.5 * float(water.radius)) + 2.0 * float(self.coupling.h)
        self.soil = DemDomain(sim, halo=reach, announce=False)
        self.water = WaterDomain(sim, halo=reach, announce=False)
        self.slab_sets = (self.soil.slabs, self.water.slabs)
        if self.comm.Get_rank() == 0:
            sim.log(f"{transport(str(sim.device))}; soil and water split into {self.size} slabs along "
                    f"{'xyz'[self.soil.slabs.axis]} (halo {reach:.3g} m); PPE: {self.water.pcg_name()} across ranks")

    def advance_phases(self, dt: float, substeps: int):
        s, w = self.soil, self.water
        if not s.slabs.decomposed:  # both phases by the same edges
            edges = equal_count_edges(np.concatenate([s.slabs.active_positions(), w.slabs.active_positions()]),
                                      self.size)
            s.slabs.decompose(edges)
            w.slabs.decompose(edges)
        else:
            s.slabs.exchange()
            w.slabs.exchange()
        self.coupling.prm.dt = float(dt)
        self.coupling.update_porosity()
        w.step(dt)
        s.substeps(dt, substeps)

    def supply_step(self):
        self.water.supply_step()

    def sync(self, whole: bool = True):
        """As :meth:`.dem_domain.DemDomain.sync`, both phases at once (the load: both phases' owned counts)."""
        self.gather_phases(whole)
        ws = self.water.water
        reduce_flags(self.comm, self.sim.status, (self.soil.dem.overflow, ws.nl_overflow, ws.ppe.overflow))

    def stats(self) -> dict:
        out = {"ranks": self.size, "soil": self.soil.slabs.stats(), "water": self.water.slabs.stats(),
               "ppe": self.water.ppe_key()}
        return out if self.water.supply is None else {**out, **self.water.supply.stats()}

    def after_load(self):
        self.soil.after_load()
        self.water.after_load()
