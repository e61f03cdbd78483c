"""The water across ranks: ISPH slabs (:mod:`.slabs`) and the pressure Poisson equation solved across them.

Halo. A rank computes every stage of the ISPH step (:mod:`warp_sphdem.solvers.isph`) for all the water it
holds, and the values of its owned particles are exact when their whole chain of supports is present: the
density (and free-surface flag) of a particle reads its neighbours within the kernel radius R, the
predicted velocity reads their densities, a row of the PPE reads the predicted velocities: 3 R. The halo is
3.5 R (the extra half for the motion of one step). The outer ghosts' values are wrong and unused: the next
step's exchange overwrites them from their owners.

PPE. The system is solved across the ranks on each rank's device (:mod:`.ppe`: CG over the owned rows,
the halo exchange of the search direction, dot products summed over the ranks).
The free-surface count and the pinned particle of a closed box are reduced before the PPE is assembled,
and the pressures of the ghosts come from their owners before the corrector.

A groundwater supply (``water.supply``) places the same particles on the same sites as on one rank
(:mod:`.supply`). At every guard check :meth:`WaterDomain.sync` reduces the guard flags and the overflow
counters and, at a frame, a checkpoint or the end, gathers the whole phase onto every rank, as the soil's
driver does.
"""

from __future__ import annotations

import numpy as np

from warp_sphdem.parallel.comm import communicator, exchange, transport
from warp_sphdem.parallel.dem_domain import longest_axis, reduce_flags
from warp_sphdem.parallel.ppe import RankCG
from warp_sphdem.parallel.rows import PhaseRows
from warp_sphdem.parallel.slabs import SlabDriver, Slabs

__all__ = ["WaterDomain", "HALO_KERNEL_RADII"]

HALO_KERNEL_RADII = 3.5


class WaterDomain(SlabDriver):
    """``halo`` (m) replaces the water's own (a coupled scene's is wider); ``announce`` prints the start line."""

    def __init__(self, sim, *, halo: float | None = None, announce: bool = True):
        self.comm = communicator()
        self.size = self.comm.Get_size()
        self.sim = sim
        self.water = sim.solvers["water"]
        rows = PhaseRows(sim.water)
        self.own_halo = HALO_KERNEL_RADII * float(self.water.radius)
        self.slabs = Slabs(self.comm, rows, longest_axis(sim.scene), halo or self.own_halo, rows.names())
        self.slab_sets = (self.slabs,)
        self.cg = RankCG(self.comm, self.water, self.slabs)
        self.supply = None
        if sim.supply is not None:
            from warp_sphdem.parallel.supply import RankSupply

            self.supply = RankSupply(self.comm, sim.supply, self.slabs, self.water)
        self.slabs.from_rank0()
        self._mass_from_rank0()
        if announce and self.comm.Get_rank() == 0:
            sim.log(f"{transport(str(sim.device))}; water split into {self.size} slabs along "
                    f"{'xyz'[self.slabs.axis]} (halo {self.slabs.halo:.3g} m); PPE: {self.pcg_name()} across ranks")

    def pcg_name(self) -> str:
        return self.cg.name()

    def ppe_key(self) -> str:
        """The solve across ranks, for ``summary.json``."""
        return self.cg.key()

    def advance_phases(self, dt: float, substeps: int):
        """One ISPH step on this rank's slab (host synchronisation at each exchange)."""
        self.slabs.advance()
        self.step(dt)

    def _mass_from_rank0(self):
        """The water masses (fitted to the settled bed at set-up in a coupled scene) are rank 0's."""
        m = self.water.p.mass
        with exchange("set-up broadcast"):
            h = self.comm.bcast(m.numpy() if self.comm.Get_rank() == 0 else None, root=0)
        m.assign(h)

    def step(self, dt: float):
        """The ISPH stages on the water this rank holds, the PPE solved across ranks."""
        w = self.water
        w.stage_neighbors()
        w.stage_predictor(dt)
        self._reduce_surface()
        w.stage_ppe(dt, solve=self.cg.solve)
        self.slabs.refresh(("pressure",), "pressure exchange")
        w.stage_corrector(dt)

    def _reduce_surface(self):
        from mpi4py import MPI

        w = self.water
        fs, pin = w.fs_count.numpy().astype(np.int32), w.pin.numpy().astype(np.int32)
        out_fs, out_pin = np.empty_like(fs), np.empty_like(pin)
        with exchange("free-surface reduction"):
            self.comm.Allreduce(fs, out_fs, op=MPI.SUM)
            self.comm.Allreduce(pin, out_pin, op=MPI.MIN)
        w.fs_count.assign(out_fs)
        w.pin.assign(out_pin)

    def supply_step(self):
        """The groundwater supply of this step across the ranks (:mod:`.supply`)."""
        self.supply.step()

    def sync(self, whole: bool = True):
        """The guard flags and the overflow counters reduced; with ``whole`` (or once the load drifted) the
        whole phase onto every rank first (:class:`.dem_domain.DemDomain`)."""
        self.gather_phases(whole)
        reduce_flags(self.comm, self.sim.status, (self.water.nl_overflow, self.water.ppe.overflow))

    def stats(self) -> dict:
        out = {"ranks": self.size, **self.slabs.stats(), "ppe": self.ppe_key()}
        return out if self.supply is None else {**out, **self.supply.stats()}

    def after_load(self):
        self.slabs.reset()
