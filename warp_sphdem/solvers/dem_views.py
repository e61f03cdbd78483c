"""Host views of the DEM solver's contact state (:class:`~warp_sphdem.solvers.dem.DemSolver`), for
statistics, tests and energy checks: each reads the device arrays back (a host synchronisation), so none
belongs in the step.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers.dem import contact as dc
from warp_sphdem.kernels.solvers.dem import walls as dw
from warp_sphdem.solvers.base import list_peak

__all__ = ["ContactViews", "live_slots"]


def live_slots(counts: np.ndarray, capacity: int) -> np.ndarray:
    """(capacity, stride) mask of the list slots that hold an entry: slot s of list position t sits at
    s * stride + t (``kernels.solvers.dem.neighbors``) and is live for s < counts[t]; later slots keep
    whatever an earlier list left there (host)."""
    return np.arange(capacity)[:, None] < np.asarray(counts)[None, :]


class ContactViews:
    """Host views mixed into :class:`~warp_sphdem.solvers.dem.DemSolver` (they read its list, wall and
    particle arrays)."""

    def slots(self):
        """Host view of the history as per-particle slots (tests, energy, statistics): arrays
        (count, capacity + walls) of partner (j >= 0, ``WALL_PARTNER0 - f`` for face f, ``CYL_PARTNER0 - c``
        for cylinder c, -1 empty; compact: the list entries in state != 0 in list order, then the walls
        touched last step), ``xi`` (m) and state."""
        n, C, W = self.p.count, self.capacity, self.n_wall
        S = C + W
        part = np.full((n, S), -1, np.int32)
        xi = np.zeros((n, S, 3), np.float32)
        flag = np.zeros((n, S), np.int32)
        if n == 0:
            return part, xi, flag
        N = self.stride
        rank = self.rank.numpy()[:n]
        cnt = self.count[0].numpy()[rank]
        ent = self.entry[0].numpy().reshape(C, N)[:, rank].T  # (n, C)
        exi = self.xi_h[0].numpy().reshape(C, N, 3)[:, rank].transpose(1, 0, 2)
        mask = self.wall_mask.numpy()[:n]
        wxi = self.wall_xi.numpy().reshape(W, N, 3)[:, :n].transpose(1, 0, 2)
        for i in range(n):
            k = 0
            for s_ in range(int(cnt[i])):
                st = int(ent[i, s_]) & 3
                if st:
                    part[i, k], flag[i, k] = int(ent[i, s_]) >> 2, st
                    if st == dc.SLOT_CONTACT:
                        xi[i, k] = exi[i, s_]
                    k += 1
            for w in range(W):
                if (int(mask[i]) >> w) & 1:
                    part[i, k] = dw.WALL_PARTNER0 - w if w < dw.WALL_FACES else dw.CYL_PARTNER0 - (w - dw.WALL_FACES)
                    xi[i, k] = wxi[i, w]
                    flag[i, k] = dc.SLOT_CONTACT
                    k += 1
        return part, xi, flag

    def _slot_view(self, which: int):
        a = self.slots()[which]
        v = wp.array(a.reshape(-1, 3) if a.ndim == 3 else a.reshape(-1), dtype=wp.vec3 if a.ndim == 3 else wp.int32,
                     device=self.device)
        return [v, v]  # indexable by ``cur``, like the double-buffered bridge counts

    partner = property(lambda self: self._slot_view(0), doc="slot partners of :meth:`slots` (host view, tests)")
    xi = property(lambda self: self._slot_view(1), doc="slot springs in m of :meth:`slots` (host view, tests)")
    flag = property(lambda self: self._slot_view(2), doc="slot states of :meth:`slots` (host view, tests)")

    def _entry_states(self) -> np.ndarray:
        """(count, capacity) pair states of the list entries, 0 past each particle's list (host)."""
        n, C = self.p.count, self.capacity
        st = self.entry[0].numpy().reshape(C, self.stride) & 3
        st[~live_slots(self.count[0].numpy(), C)] = 0
        return st[:, self.rank.numpy()[:n]].T

    def contact_counts(self) -> np.ndarray:
        """Pairs with history (contacts and bridges) plus walls touched, per particle (host)."""
        mask = self.wall_mask.numpy()[: self.p.count]
        walls = sum(((mask >> w) & 1) for w in range(self.n_wall))
        return (self._entry_states() != 0).sum(axis=1) + walls

    def list_lengths(self) -> np.ndarray:
        """Neighbour-list candidates per particle (host)."""
        return self.count[0].numpy()[self.rank.numpy()[: self.p.count]]

    def list_fill(self) -> tuple[int, int]:
        """(longest list of any build, ``soil.contact_capacity``): the run's near-capacity warning (host)."""
        return list_peak(int(self.list_lengths().max()) if self.p.count else 0, self.overflow, self.capacity)

    def energy(self) -> dict:
        """Mechanical energy in J (host, O(N^2) in the pair search: for tests with a few hundred particles):
        translational and rotational kinetic, gravitational (relative to z = 0 along the gravity vector) and
        the elastic energy of the normal and tangential springs of particle and wall contacts."""
        p = self.p
        n = p.count
        live = p.active.numpy()[:n] != 0
        x = p.x.numpy()[:n].astype(np.float64)
        v = p.v.numpy()[:n].astype(np.float64)
        w = self.omega.numpy()[:n].astype(np.float64)
        r = p.radius.numpy()[:n].astype(np.float64)
        m = p.mass.numpy()[:n].astype(np.float64)
        g = np.array([self.gravity[0], self.gravity[1], self.gravity[2]], np.float64)
        soil = self.scene.soil
        k, kt = soil.stiffness, soil.stiffness * soil.tangential_stiffness_ratio
        ke = 0.5 * (m * (v ** 2).sum(1))[live].sum()
        kr = 0.5 * (0.4 * m * r * r * (w ** 2).sum(1))[live].sum()
        pe = -(m * (x @ g))[live].sum()
        el = 0.0
        idx = np.nonzero(live)[0]
        for a in idx:
            d = np.linalg.norm(x[idx] - x[a], axis=1)
            ov = r[idx] + r[a] - d
            ov[idx == a] = 0.0
            el += 0.25 * k * (np.maximum(ov, 0.0) ** 2).sum()  # half of each pair per side
        b = self.boundary
        lo, hi = np.array([b.lo[0], b.lo[1], b.lo[2]]), np.array([b.hi[0], b.hi[1], b.hi[2]])
        for f in range(6):
            if (b.open_faces >> f) & 1:
                continue
            a = f // 2
            dist = (x[idx, a] - lo[a]) if f % 2 == 0 else (hi[a] - x[idx, a])
            el += 0.5 * k * (np.maximum(r[idx] - dist, 0.0) ** 2).sum()
        part, xi, _ = self.slots()
        xi = xi.astype(np.float64)
        s2 = (xi ** 2).sum(-1)
        wall = part < -1
        pair = part >= 0
        et = 0.5 * kt * (s2 * wall)[live].sum() + 0.25 * kt * (s2 * pair)[live].sum()
        return {"kinetic": float(ke), "rotational": float(kr), "gravity": float(pe), "elastic": float(el + et),
                "total": float(ke + kr + pe + el + et)}
