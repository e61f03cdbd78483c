"""One phase split into slabs of equal active-particle count along an axis: ownership, ghosts, migration.

Every rank holds the phase's arrays in the same slots (:mod:`.rows`) and works on a part: it *owns* the
particles in its slab and holds *ghost* copies of the particles of other slabs within ``halo`` of it; every
other slot is masked on that rank (``active = 0``, parked far away), so grids, lists and integrators skip
it. :meth:`Slabs.exchange` (once per outer step) sends the full rows of the owned particles that left the
slab to their new owner and every owned particle within another slab's halo to that rank as a ghost, in one
exchange; :meth:`Slabs.refresh` updates the ghosts between stages; :meth:`Slabs.gather` puts every owner's
rows on every rank (the host-synchronised points: guard checks, frames, checkpoints), after which the next
:meth:`Slabs.decompose` draws the slabs again (the load rebalanced).
"""

from __future__ import annotations

import numpy as np

from warp_sphdem.parallel.comm import exchange

__all__ = ["Slabs", "SlabDriver", "FAR", "REBALANCE_DRIFT", "drifted", "equal_count_edges"]

FAR = 1.0e15  # m: where a masked slot is parked (no grid cell, no contact; its square stays finite)
# the busiest rank's owned particles over the mean above which a guard check draws the slabs again
REBALANCE_DRIFT = 1.1


def drifted(comm, owned: int) -> bool:
    """Whether the ranks' owned counts drifted apart by more than ``REBALANCE_DRIFT`` (a collective)."""
    with exchange("load balance"):
        counts = np.asarray(comm.allgather(int(owned)), float)
    mean = float(counts.mean())
    return mean > 0.0 and float(counts.max()) > REBALANCE_DRIFT * mean


def equal_count_edges(xa: np.ndarray, size: int) -> np.ndarray:
    """The ``size - 1`` inner slab edges that split the coordinates ``xa`` into equal counts."""
    return np.quantile(xa, np.arange(1, size) / size) if len(xa) else np.zeros(size - 1)


class Slabs:
    def __init__(self, comm, rows, axis: int, halo: float, ghost_fields):
        self.comm, self.rank, self.size = comm, comm.Get_rank(), comm.Get_size()
        self.rows, self.axis, self.halo, self.ghost_fields = rows, int(axis), float(halo), tuple(ghost_fields)
        self.n = rows.n
        self.edges = np.zeros(self.size - 1)
        self.owned = np.zeros(self.n, bool)
        self.present = np.ones(self.n, bool)
        self.sends = [np.zeros(0, np.int64)] * self.size
        self.migrated = 0
        self.held = (0, 0)  # slots present and owned at the last exchange
        self.decomposed = False  # False: every rank holds the whole phase (set-up, after a gather or a load)

    def from_rank0(self):
        """Every rank takes rank 0's rows (the set-up ran on every rank; on a GPU its atomic sums may round
        differently from rank to rank)."""
        ids = np.arange(self.n)
        with exchange("set-up broadcast"):
            rows = self.comm.bcast(self.rows.get(ids) if self.rank == 0 else None, root=0)
        if self.rank != 0:
            self.rows.put(ids, rows)

    def _x_axis(self, ids=None) -> np.ndarray:
        return np.nan_to_num(self.rows.column("x", ids, self.axis))

    def owner_of(self, xa: np.ndarray) -> np.ndarray:
        """The rank whose slab holds each coordinate ``xa`` along the axis."""
        return np.searchsorted(self.edges, xa, side="right")

    def _arrived(self, ids):
        if "x_build" in self.rows.slot:  # the DEM's list: a new partner or owner rebuilds it (history kept)
            self.rows.set("x_build", ids, FAR)

    def active_positions(self) -> np.ndarray:
        """The active particles' coordinates along the axis (every rank holds the whole phase here)."""
        act = self.rows.column("active") != 0
        return self._x_axis()[act]

    def decompose(self, edges=None):
        """Slabs of equal active-particle count, drawn from the whole phase (every rank holds it here), or
        the given inner ``edges`` (a coupled scene splits both phases alike)."""
        xa = self._x_axis()
        self.edges = np.asarray(edges) if edges is not None else equal_count_edges(self.active_positions(),
                                                                                      self.size)
        self.owned = self.owner_of(xa) == self.rank
        self.present = np.ones(self.n, bool)
        self.exchange()
        self._arrived(np.flatnonzero(self.present))  # new slabs
        self.decomposed = True

    def advance(self):
        """Before a step: slabs drawn afresh from the whole phase, or the migration and ghost exchange."""
        if self.decomposed:
            self.exchange()
        else:
            self.decompose()

    def reset(self):
        """A checkpoint was put back on every rank alike: the next step draws the slabs from it."""
        self.present = np.ones(self.n, bool)
        self.decomposed = False

    def _near(self, xa: np.ndarray) -> list:
        """Per rank, which of the positions ``xa`` lie within the halo of its slab."""
        lo = np.concatenate([[-np.inf], self.edges]) - self.halo
        hi = np.concatenate([self.edges, [np.inf]]) + self.halo
        return [(xa >= lo[s]) & (xa < hi[s]) for s in range(self.size)]

    def _ghost_sends(self) -> list:
        ids = np.flatnonzero(self.owned)
        near = self._near(self._x_axis(ids))
        return [ids[near[s]] if s != self.rank else np.zeros(0, np.int64) for s in range(self.size)]

    def exchange(self):
        """Migration and ghosts in one exchange: the full rows of the owned particles that left the slab go
        to their new owner, and every owned particle (leaving ones included) goes as a ghost to each other
        rank, but the new owner, whose halo holds it; one that left stays a ghost where it came from while it
        is within that halo. Every rank so ends with its new owned set and, once each, the particles of
        other slabs within its halo."""
        ids = np.flatnonzero(self.owned)
        xa = self._x_axis(ids)
        dest, near = self.owner_of(xa), self._near(xa)
        empty = np.zeros(0, np.int64)
        payload = []
        for s in range(self.size):
            mig = ids[dest == s] if s != self.rank else empty
            gho = ids[near[s] & (dest != s)] if s != self.rank else empty
            payload.append((mig, self.rows.get(mig), gho, self.rows.get(gho, self.ghost_fields))
                           if len(mig) or len(gho) else None)
        with exchange("migration and ghost exchange"):
            got = [g for g in self.comm.alltoall(payload) if g is not None]
        leaving = dest != self.rank
        self.owned[ids[leaving]] = False
        present = self.owned.copy()
        present[ids[leaving & near[self.rank]]] = True
        for mig, mrows, gho, grows in got:
            self._take_migrants(mig, mrows)
            self.owned[mig] = True
            present[mig] = True
            self.migrated += len(mig)
            self.rows.put(gho, grows)
            present[gho] = True
        self._mask(present)
        self.sends = self._ghost_sends()
        self.held = (int(present.sum()), int(self.owned.sum()))

    def _take_migrants(self, ids, rows: dict):
        """The rows of particles that now belong to this rank. One that was listed here as a ghost at the
        last list build, and present since, keeps this rank's list rows: its partners were all present
        then (it lay within one cell of the slab, well inside the halo), its pairs' history evolved here
        from the owner's positions and velocities as on the owner, and the build positions of both ends
        are this rank's, so the list stays valid without a rebuild. Any other takes the owner's rows
        whole, list entries with their history included, and forces a rebuild that carries that history
        on by partner id."""
        if "x_build" not in self.rows.slot or len(ids) == 0:
            self.rows.put(ids, rows)
            self._arrived(ids)
            return
        listed = self.present[ids] & (np.abs(self.rows.column("x_build", ids)).max(axis=1) < 0.1 * FAR)
        own_list = {"x_build"} | set(self.rows.listed)
        kept = {k: v[listed] for k, v in rows.items() if k not in own_list}
        self.rows.put(ids[listed], kept)
        fresh = ~listed
        self.rows.put(ids[fresh], {k: v[fresh] for k, v in rows.items()})
        self._arrived(ids[fresh])

    def _mask(self, present: np.ndarray):
        """Slots that became present are new partners; those no longer present are masked and parked."""
        self._arrived(np.flatnonzero(present & ~self.present))
        left = np.flatnonzero(self.present & ~present)
        self.rows.set("active", left, 0)
        self.rows.set("x", left, FAR)
        self.present = present

    def release(self, ids):
        """This rank no longer owns ``ids`` (they went to another rank outside the exchange)."""
        self.owned[ids] = False

    def adopt(self, ids, rows: dict):
        """Particles that came from another rank outside the exchange, with their rows: owned here."""
        self.rows.put(ids, rows)
        self.owned[ids] = True
        self.present[ids] = True

    def refresh(self, fields, what: str = "ghost refresh"):
        """The ghosts' ``fields`` from their owners."""
        payload = [(idx, self.rows.get(idx, fields)) if len(idx) and s != self.rank else None
                   for s, idx in enumerate(self.sends)]
        with exchange(what):
            got = self.comm.alltoall(payload)
        for g in got:
            if g is not None:
                self.rows.put(*g)

    def gather(self):
        """Every owner's rows onto every rank: each then holds the whole phase, unmasked (nothing to do
        where it already does)."""
        if not self.decomposed:
            return
        ids = np.flatnonzero(self.owned)
        with exchange("gather of the whole phase"):
            got = self.comm.allgather((ids, self.rows.get(ids)))
        for r, (idx, rows) in enumerate(got):
            if r != self.rank:
                self.rows.put(idx, rows)
        self.present = np.ones(self.n, bool)
        self.decomposed = False

    def layout(self) -> tuple:
        """Host copies of which slots this rank owns and holds (a snapshot's companion: the device arrays
        alone do not say which of their rows are this rank's)."""
        return (self.edges.copy(), self.owned.copy(), self.present.copy(), list(self.sends), self.held,
                self.decomposed)

    def restore(self, layout: tuple):
        """The ownership of :meth:`layout`, for device arrays put back from the same moment."""
        edges, owned, present, sends, self.held, self.decomposed = layout
        self.edges, self.owned, self.present, self.sends = edges.copy(), owned.copy(), present.copy(), list(sends)

    def owned_count(self) -> int:
        return int(self.owned.sum()) if self.decomposed else 0

    def stats(self) -> dict:
        with exchange("statistics"):
            migrated = self.comm.allreduce(int(self.migrated))
            held = self.comm.allreduce(np.asarray(self.held, np.int64))
        # held / owned: 1 without ghosts; the work a rank does beyond its share
        return {"axis": "xyz"[self.axis], "halo_m": self.halo, "migrations": migrated,
                "held_per_owned": float(held[0] / held[1]) if held[1] else None,
                "slab_edges_m": [float(e) for e in self.edges]}


class SlabDriver:
    """What every multi-rank driver shares over its phases' slabs (``slab_sets``; a coupled scene's two
    are drawn by the same edges, so they are gathered together): the gather of a guard check, and the
    layout a snapshot keeps."""

    slab_sets: tuple = ()

    def gather_phases(self, whole: bool):
        """The whole phases onto every rank where ``whole``, or once the ranks' owned counts (all phases
        together) drifted apart; the step after a gather draws the slabs again."""
        if whole or drifted(self.comm, sum(s.owned_count() for s in self.slab_sets)):
            for s in self.slab_sets:
                s.gather()

    def layout(self) -> tuple:
        return tuple(s.layout() for s in self.slab_sets)

    def restore(self, layout: tuple):
        for s, lay in zip(self.slab_sets, layout):
            s.restore(lay)
