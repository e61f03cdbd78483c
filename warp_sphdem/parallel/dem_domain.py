"""The soil split across ranks: slabs of equal particle count along the domain's longest axis.

Storage: every rank holds the whole phase's arrays in the same slots (:mod:`.rows`), and works on a part.
A rank *owns* the particles in its slab and integrates them; it also holds *ghost* copies of the particles
of other slabs within ``halo`` of its own (twice the DEM's grid cell: the reach of a contact or bridge,
2 r_max + s_max + skin, with room for the motion of one outer step). Every other slot is masked on that rank
(``active = 0``, parked far away), so the neighbour grid, the list build, the contacts and the integrator
skip it. Per outer step:

1. migration: an owned particle whose position left the slab goes to the slab's rank with all its rows
   (every per-particle array of the phase and its contact history, :mod:`.rows`);
2. ghosts: each rank sends the particles within ``halo`` of another slab to that rank (one exchange with
   the migration); a slot that becomes present gets its list build position reset, so the next step
   rebuilds the Verlet list (history kept);
3. before every DEM sub-step after the first, the ghosts' positions, velocities, spins and bridge counts
   are refreshed from their owners, and each sub-step tests every particle for a list rebuild.

At every guard check (each ``time.guard_interval`` steps, each frame, the end), :meth:`sync` gathers every
owner's rows onto every rank and reduces the guard flags and the list overflow: the frames, metrics,
summary and checkpoints that follow read the whole phase, on every rank alike, exactly as on one rank. The
step after it draws the slabs again from the active particles (the load rebalanced) and masks again.

The time step, guards and metrics need no further reduction: the step depends only on the scene and the
particles' constants, identical on every rank. The set-up (the dry pre-settle) runs on every rank alike,
and every rank then takes rank 0's state of the phase.
"""

from __future__ import annotations

import numpy as np

from warp_sphdem.parallel.comm import communicator, exchange, transport
from warp_sphdem.parallel.rows import GHOST_FIELDS, SUBSTEP_FIELDS, SoilRows
from warp_sphdem.scene.config import SceneError

__all__ = ["DemDomain", "FAR"]

FAR = 1.0e15  # m: where a masked slot is parked (no grid cell, no contact; its square stays finite)
AXES = "xyz"


class DemDomain:
    def __init__(self, sim):
        comm = communicator()
        self.comm, self.rank, self.size = comm, comm.Get_rank(), comm.Get_size()
        self._check_supported(sim)
        self.sim = sim
        self.dem = sim.solvers["soil"]
        self.rows = SoilRows(sim.soil, self.dem)
        self.n = sim.soil.count
        dom = sim.scene.domain
        self.axis = int(np.argmax(np.asarray(dom.hi, float) - np.asarray(dom.lo, float)))
        self.halo = 2.0 * float(self.dem.cell_size)
        self.edges = np.zeros(self.size - 1)
        self.owned = np.zeros(self.n, bool)
        self.present = np.ones(self.n, bool)
        self.sends = [np.zeros(0, np.int64)] * self.size
        self.decomposed = False
        self.migrated = 0
        self._from_rank0()
        if self.rank == 0:
            sim.log(f"{transport(str(sim.device))}; soil split into {self.size} slabs along "
                    f"{AXES[self.axis]} (halo {self.halo:.3g} m)")

    def _check_supported(self, sim):
        from warp_sphdem.solvers.dem import DemSolver

        soil = sim.solvers.get("soil")
        if sim.water is not None or not isinstance(soil, DemSolver) or sim.supply is not None:
            raise SceneError(f"{sim.scene.scene.name}: running on {self.size} MPI ranks needs a scene of DEM soil "
                             f"alone (no water, modules.dem = true); run this scene on one rank")

    def _from_rank0(self):
        """Every rank starts from rank 0's phase: the set-up (the dry pre-settle) ran on every rank, and
        on a GPU its atomic sums may round differently from rank to rank."""
        ids = np.arange(self.n)
        with exchange("set-up broadcast"):
            rows = self.comm.bcast(self.rows.get(ids) if self.rank == 0 else None, root=0)
        if self.rank != 0:
            self.rows.put(ids, rows)

    # ---- the step -----------------------------------------------------------------------------------
    def advance_phases(self, dt: float, substeps: int):
        """The soil's part of one outer step on this rank's slab (host synchronisation at each exchange)."""
        if not self.decomposed:
            self._decompose()
        else:
            self._exchange()
        for k in range(substeps):
            if k:
                self._refresh()
            self.dem.step(dt / substeps, full_check=True)

    def _x_axis(self, ids=None) -> np.ndarray:
        x = self.rows.slot["x"].numpy()[: self.n, self.axis]
        return np.nan_to_num(x if ids is None else x[ids])

    def _owner_of(self, xa: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.edges, xa, side="right")

    def _decompose(self):
        """Slabs of equal active-particle count, drawn from the whole phase (every rank holds it here)."""
        xa = self._x_axis()
        act = self.rows.slot["active"].numpy()[: self.n] != 0
        c = xa[act] if act.any() else xa
        self.edges = (np.quantile(c, np.arange(1, self.size) / self.size) if len(c)
                      else np.zeros(self.size - 1))
        self.owned = self._owner_of(xa) == self.rank
        self.present = np.ones(self.n, bool)
        self._exchange()
        self.rows.set("x_build", np.flatnonzero(self.present), FAR)  # new slabs: every list is rebuilt
        self.decomposed = True

    def _alltoall(self, what: str, send: list, names=None) -> list:
        payload = [(idx, self.rows.get(idx, names)) if len(idx) and s != self.rank else None
                   for s, idx in enumerate(send)]
        with exchange(what):
            got = self.comm.alltoall(payload)
        return [g for g in got if g is not None]

    def _near(self, xa: np.ndarray) -> list:
        """Per rank, which of the positions ``xa`` lie within the halo of its slab."""
        lo = np.concatenate([[-np.inf], self.edges]) - self.halo
        hi = np.concatenate([self.edges, [np.inf]]) + self.halo
        return [(xa >= lo[s]) & (xa < hi[s]) for s in range(self.size)]

    def _ghost_sends(self) -> list:
        ids = np.flatnonzero(self.owned)
        near = self._near(self._x_axis(ids))
        return [ids[near[s]] if s != self.rank else np.zeros(0, np.int64) for s in range(self.size)]

    def _exchange(self):
        """Migration and ghosts in one exchange. Each rank sends the full rows of the owned particles that
        left its slab to their new owner, and every owned particle (leaving ones included) as a ghost to each
        other rank, but the new owner, whose slab's halo holds it; a particle that left stays a ghost where
        it came from if it is still within that halo. So every rank ends with the particles of other slabs
        within its halo, each sent once, and with its new owned set."""
        ids = np.flatnonzero(self.owned)
        xa = self._x_axis(ids)
        dest, near = self._owner_of(xa), self._near(xa)
        empty = np.zeros(0, np.int64)
        payload = []
        for s in range(self.size):
            mig = ids[dest == s] if s != self.rank else empty
            gho = ids[near[s] & (dest != s)] if s != self.rank else empty
            payload.append((mig, self.rows.get(mig), gho, self.rows.get(gho, GHOST_FIELDS))
                           if len(mig) or len(gho) else None)
        with exchange("migration and ghost exchange"):
            got = [g for g in self.comm.alltoall(payload) if g is not None]
        leaving = dest != self.rank
        self.owned[ids[leaving]] = False
        present = self.owned.copy()
        present[ids[leaving & near[self.rank]]] = True
        for mig, mrows, gho, grows in got:
            self.rows.put(mig, mrows)
            self.owned[mig] = True
            present[mig] = True
            self.rows.set("x_build", mig, FAR)
            self.migrated += len(mig)
            self.rows.put(gho, grows)
            present[gho] = True
        self._mask(present)
        self.sends = self._ghost_sends()

    def _mask(self, present: np.ndarray):
        """Slots that became present rebuild the list; those no longer present are masked and parked."""
        arrived = np.flatnonzero(present & ~self.present)
        left = np.flatnonzero(self.present & ~present)
        self.rows.set("x_build", arrived, FAR)
        self.rows.set("active", left, 0)
        self.rows.set("x", left, FAR)
        self.present = present

    def _refresh(self):
        for idx, rows in self._alltoall("ghost refresh", self.sends, SUBSTEP_FIELDS):
            self.rows.put(idx, rows)

    # ---- host-synchronised points -------------------------------------------------------------------
    def sync(self):
        """Every owner's rows onto every rank; the guard flags and the list overflow reduced."""
        from mpi4py import MPI

        if self.decomposed:
            ids = np.flatnonzero(self.owned)
            with exchange("gather of the whole phase"):
                got = self.comm.allgather((ids, self.rows.get(ids)))
            for r, (idx, rows) in enumerate(got):
                if r != self.rank:
                    self.rows.put(idx, rows)
            self.present = np.ones(self.n, bool)
            self.decomposed = False
        status = self.sim.status
        s = status.numpy().astype(np.int32)
        ov = self.dem.overflow.numpy().astype(np.int32)
        out_s, out_ov = np.empty_like(s), np.empty_like(ov)
        with exchange("guard reduction"):
            self.comm.Allreduce(s[:1], out_s[:1], op=MPI.MAX)  # the worst cause
            self.comm.Allreduce(s[1:], out_s[1:], op=MPI.MIN)  # the first particle of each cause
            self.comm.Allreduce(ov, out_ov, op=MPI.MAX)
        status.assign(out_s)
        self.dem.overflow.assign(out_ov)

    def stats(self) -> dict:
        """For ``summary.json`` (every rank calls it: the migration count is summed)."""
        with exchange("statistics"):
            migrated = self.comm.allreduce(int(self.migrated))
        return {"ranks": self.size, "axis": AXES[self.axis], "halo_m": self.halo, "migrations": migrated,
                "slab_edges_m": [float(e) for e in self.edges]}

    def after_load(self):
        """A checkpoint was put back on every rank alike: the next step draws the slabs from it."""
        self.present = np.ones(self.n, bool)
        self.decomposed = False

