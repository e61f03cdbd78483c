"""Soil without contacts across ranks (``modules.dem = false``, the ``free-fall`` scene): slabs, no ghosts.

A ballistic particle reads no neighbour, so the slabs (:mod:`.slabs`) have no halo: each outer step
migrates the particles that left a slab to their new owner with all their rows, and each rank integrates
the particles it owns. At every guard check :meth:`BallisticDomain.sync` reduces the guard flags and, at a
frame, a checkpoint or the end, gathers the whole phase onto every rank, as the DEM's driver does (:mod:`.dem_domain`).
"""

from __future__ import annotations

from warp_sphdem.parallel.comm import communicator, transport
from warp_sphdem.parallel.dem_domain import longest_axis, reduce_flags
from warp_sphdem.parallel.rows import PhaseRows
from warp_sphdem.parallel.slabs import SlabDriver, Slabs

__all__ = ["BallisticDomain"]


class BallisticDomain(SlabDriver):
    def __init__(self, sim):
        self.comm = communicator()
        self.size = self.comm.Get_size()
        self.sim = sim
        self.soil = sim.solvers["soil"]
        self.slabs = Slabs(self.comm, PhaseRows(sim.soil), longest_axis(sim.scene), 0.0, ())
        self.slab_sets = (self.slabs,)
        self.slabs.from_rank0()
        if self.comm.Get_rank() == 0:
            sim.log(f"{transport(str(sim.device))}; soil split into {self.size} slabs along "
                    f"{'xyz'[self.slabs.axis]} (no contacts: no halo)")

    def advance_phases(self, dt: float, substeps: int):
        self.slabs.advance()
        for _ in range(substeps):
            self.soil.step(dt / substeps)

    def sync(self, whole: bool = True):
        self.gather_phases(whole)
        reduce_flags(self.comm, self.sim.status)

    def stats(self) -> dict:
        return {"ranks": self.size, **self.slabs.stats()}

    def after_load(self):
        self.slabs.reset()
