"""Per-particle rows of a phase as host arrays: what a migrating particle carries and what a ghost
needs.

Every rank holds the arrays of the whole phase in the same slots (slot i is particle i everywhere, built
from the same scene), so a partner id in the DEM's contact history means the same particle on every rank
and needs no re-keying on arrival. A particle's rows are: every per-particle array of the phase
(``state.FIELDS`` and the base arrays), and the DEM's: build position, wall springs (``w * stride + i``),
bridge counts, and its Verlet-list entries with their history, stored at the particle's list position
``t = rank[i]`` (``s * stride + t``, see ``kernels/solvers/dem/neighbors.py``). The list position differs
between ranks (each sorts its own particles), so entries are read at the sender's position and written at
the receiver's; the receiver's next list build carries the history on as on one rank.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PhaseRows", "GHOST_FIELDS", "SUBSTEP_FIELDS"]

# what a neighbour's contact kernel reads of a ghost (positions, velocities, spin, flags, bridge counts)
GHOST_FIELDS = ("x", "v", "omega", "active", "retired_step", "saturation", "nbridge0", "nbridge1")
# what changes between two DEM sub-steps (the flags change only at the guard, after the last)
SUBSTEP_FIELDS = ("x", "v", "omega", "nbridge0", "nbridge1")


class PhaseRows:
    """The rows of one phase's particles; with ``dem`` (the soil's solver) its list rows too."""

    def __init__(self, particles, dem=None):
        p, self.dem = particles, dem
        self.n = p.count
        self.slot = {"x": p.x, "v": p.v, "active": p.active, "saturation": p.saturation}
        self.slot.update(p.fields)
        self.slot_strided, self.listed = {}, {}
        if dem is not None:
            self.slot.update({"x_build": dem.x_build, "wall_mask": dem.wall_mask,
                              "nbridge0": dem.nbridge[0], "nbridge1": dem.nbridge[1]})
            self.slot_strided = {"wall_xi": (dem.wall_xi, dem.n_wall)}
            self.listed = {"count": (dem.count[0], 1), "entry": (dem.entry[0], dem.capacity),
                           "xi_h": (dem.xi_h[0], dem.capacity)}
            if dem.params.cohesion:
                self.listed.update({"bvol": (dem.bvol[0], dem.capacity), "bforce": (dem.bforce[0], dem.capacity)})
        self.device = p.x.device

    def names(self):
        return list(self.slot) + list(self.slot_strided) + list(self.listed)

    def _rows(self, a, k: int):
        """The array's host view as (k, stride, ...)."""
        h = a.numpy()
        return h.reshape((k, self.dem.stride) + h.shape[1:])

    def get(self, ids: np.ndarray, names=None) -> dict:
        """Host copies of the rows of particles ``ids``."""
        names = names or self.names()
        out = {}
        t = None
        for n in names:
            if n in self.slot:
                out[n] = self.slot[n].numpy()[ids].copy()
            elif n in self.slot_strided:
                a, k = self.slot_strided[n]
                out[n] = self._rows(a, k)[:, ids].swapaxes(0, 1).copy()
            else:
                if t is None:
                    t = self.dem.rank.numpy()[ids]
                a, k = self.listed[n]
                out[n] = self._rows(a, k)[:, t].swapaxes(0, 1).copy()
        return out

    def put(self, ids: np.ndarray, rows: dict):
        """Write rows (from :meth:`get` on any rank) into this rank's arrays."""
        if len(ids) == 0:
            return
        t = None
        for n, r in rows.items():
            if n in self.slot:
                a = self.slot[n]
                h = a.numpy()
                h[ids] = r
            elif n in self.slot_strided:
                a, k = self.slot_strided[n]
                h = self._rows(a, k)
                h[:, ids] = r.swapaxes(0, 1)
            else:
                if t is None:
                    t = self.dem.rank.numpy()[ids]
                a, k = self.listed[n]
                h = self._rows(a, k)
                h[:, t] = r.swapaxes(0, 1)
            if not a.device.is_cpu:  # a device array: the host copy goes back
                a.assign(h.reshape(a.numpy().shape))

    def set(self, name: str, ids: np.ndarray, value):
        """One slot field of ``ids`` set to ``value``."""
        a = self.slot[name]
        h = a.numpy()
        h[ids] = value
        if not a.device.is_cpu:
            a.assign(h)
