"""The soil across ranks: DEM slabs (:mod:`.slabs`) along the domain's longest axis.

The halo is twice the DEM's grid cell: the reach of a contact or a liquid bridge (2 r_max + s_max + skin)
with room for the motion of one outer step. Per outer step: one migration and ghost exchange (a particle
that left its slab carries every per-particle array of the phase and its contact history, :mod:`.rows`; a
slot that becomes present resets its list build position, so the next step rebuilds the Verlet list with
the history kept); before every DEM sub-step after the first, the ghosts' positions, velocities, spins and
bridge counts come from their owners; every sub-step tests every particle for a list rebuild.

At every guard check (each ``time.guard_interval`` steps) :meth:`DemDomain.sync` reduces the guard flags
and the list overflow; at a frame, a checkpoint, the end or a tripped guard it first gathers the whole
phase onto every rank, so the frames, metrics, summary and checkpoints that follow read the whole phase on
every rank alike, exactly as on one rank, and the step after it draws the slabs again. Between frames the
slabs are drawn again only when the ranks' owned counts drift apart by more than ``slabs.REBALANCE_DRIFT``. The time step needs no reduction: it depends only on the
scene and the particles' constants, identical on every rank. The set-up (the dry pre-settle) runs on every
rank alike, and every rank then takes rank 0's state of the phase.
"""

from __future__ import annotations

import numpy as np

from warp_sphdem.parallel.comm import communicator, exchange, transport
from warp_sphdem.parallel.rows import GHOST_FIELDS, SUBSTEP_FIELDS, PhaseRows
from warp_sphdem.parallel.slabs import SlabDriver, Slabs

__all__ = ["DemDomain", "longest_axis", "reduce_flags"]


def longest_axis(scene) -> int:
    dom = scene.domain
    return int(np.argmax(np.asarray(dom.hi, float) - np.asarray(dom.lo, float)))


def reduce_flags(comm, status, maxed=()):
    """The guard flags (worst cause, first particle of each) and the ``maxed`` int arrays, over all ranks."""
    from mpi4py import MPI

    s = status.numpy().astype(np.int32)
    out = np.empty_like(s)
    with exchange("guard reduction"):
        comm.Allreduce(s[:1], out[:1], op=MPI.MAX)
        comm.Allreduce(s[1:], out[1:], op=MPI.MIN)
        status.assign(out)
        for a in maxed:
            h = a.numpy().astype(np.int32)
            o = np.empty_like(h)
            comm.Allreduce(h, o, op=MPI.MAX)
            a.assign(o)


class DemDomain(SlabDriver):
    """``halo`` (m) replaces the soil's own (a coupled scene's is wider); ``announce`` prints the start line."""

    def __init__(self, sim, *, halo: float | None = None, announce: bool = True):
        self.comm = communicator()
        self.size = self.comm.Get_size()
        self.sim = sim
        self.dem = sim.solvers["soil"]
        self.own_halo = 2.0 * float(self.dem.cell_size)
        self.slabs = Slabs(self.comm, PhaseRows(sim.soil, self.dem), longest_axis(sim.scene),
                           halo or self.own_halo, GHOST_FIELDS)
        self.slab_sets = (self.slabs,)
        self.slabs.from_rank0()
        if announce and self.comm.Get_rank() == 0:
            sim.log(f"{transport(str(sim.device))}; soil split into {self.size} slabs along "
                    f"{'xyz'[self.slabs.axis]} (halo {self.slabs.halo:.3g} m)")

    def advance_phases(self, dt: float, substeps: int):
        """The soil's part of one outer step on this rank's slab (host synchronisation at each exchange)."""
        self.slabs.advance()
        self.substeps(dt, substeps)

    def substeps(self, dt: float, substeps: int):
        """The DEM sub-steps, the ghosts refreshed between them."""
        for k in range(substeps):
            if k:
                self.slabs.refresh(SUBSTEP_FIELDS)
            self.dem.step(dt / substeps, full_check=True)

    def sync(self, whole: bool = True):
        """The guard flags and the list overflow reduced; with ``whole`` (or once the load drifted) the
        whole phase onto every rank first."""
        self.gather_phases(whole)
        reduce_flags(self.comm, self.sim.status, (self.dem.overflow,))

    def stats(self) -> dict:
        """For ``summary.json`` (every rank calls it: the migration count is summed)."""
        return {"ranks": self.size, **self.slabs.stats()}

    def after_load(self):
        """A checkpoint was put back on every rank alike: the next step draws the slabs from it."""
        self.slabs.reset()
