"""The water across ranks: ISPH slabs (:mod:`.slabs`) and the pressure Poisson equation solved across them.

Halo. A rank computes every stage of the ISPH step (:mod:`warp_sphdem.solvers.isph`) for all the water it
holds, and the values of its owned particles are exact when their whole chain of supports is present: the
density (and free-surface flag) of a particle reads its neighbours within the kernel radius R, the
predicted velocity reads their densities, a row of the PPE reads the predicted velocities: 3 R. The halo is
3.5 R (the extra half for the motion of one step). The outer ghosts' values are wrong and unused: the next
step's exchange overwrites them from their owners.

PPE. Each rank assembles the system of the water it holds (``ppe_assemble``, as on one rank) and keeps
the rows of its owned particles. Preconditioned conjugate gradients run over those rows, on the host in
float64: each iteration exchanges the search direction of the owned particles that are ghosts elsewhere
(the halo exchange of the mat-vec) and sums the dot products over all ranks (``allreduce``); the stopping
rule is one rank's, |r| <= ``water.ppe_tolerance`` |b| over the whole system. The preconditioner is the
scene's: Jacobi, or where ``water.ppe_preconditioner`` resolves to the multigrid, a rank-local one: the
hybrid cycle (M = w D^-1 + P V_c P^T, no pass over the fine matrix) over the owned rows alone, the ghost
rows in no aggregate. That is the block of M on each rank's rows, symmetric positive definite as a whole,
so CG stays valid; it sees no coupling across a slab face, so the iterations grow with the rank count
(``tests/test_mpi.py`` measures them against one rank's cycle and against Jacobi).
The free-surface count and the pinned particle of a closed box are reduced before the PPE is assembled,
and the pressures of the ghosts come from their owners before the corrector.

At every guard check :meth:`WaterDomain.sync` gathers the whole phase onto every rank and reduces the guard
flags and the overflow counters, as the soil's driver does.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import pcg as pcgk
from warp_sphdem.parallel.comm import communicator, exchange, transport
from warp_sphdem.parallel.dem_domain import longest_axis, reduce_flags
from warp_sphdem.parallel.rows import PhaseRows
from warp_sphdem.parallel.slabs import Slabs
from warp_sphdem.solvers.multigrid import AggregationMultigrid

__all__ = ["WaterDomain", "HALO_KERNEL_RADII"]

HALO_KERNEL_RADII = 3.5


class WaterDomain:
    """``halo`` (m) replaces the water's own (a coupled scene's is wider); ``announce`` prints the start line."""

    def __init__(self, sim, *, halo: float | None = None, announce: bool = True):
        self.comm = communicator()
        self.size = self.comm.Get_size()
        self.sim = sim
        self.water = sim.solvers["water"]
        rows = PhaseRows(sim.water)
        self.own_halo = HALO_KERNEL_RADII * float(self.water.radius)
        self.slabs = Slabs(self.comm, rows, longest_axis(sim.scene), halo or self.own_halo, rows.names())
        self.cg_iterations = 0
        self.mg = None
        w = self.water
        if w.preconditioner == "multigrid":
            m = max(w.ppe.n, 1)
            self.mg = AggregationMultigrid(w.grid, m, w.device, cycle="hybrid")
            self._mg_r = wp.zeros(m, dtype=float, device=w.device)
            self._mg_z = wp.zeros(m, dtype=float, device=w.device)
            self._mg_dirichlet = wp.zeros_like(w.dirichlet)
        self.slabs.from_rank0()
        self._mass_from_rank0()
        if announce and self.comm.Get_rank() == 0:
            sim.log(f"{transport(str(sim.device))}; water split into {self.size} slabs along "
                    f"{'xyz'[self.slabs.axis]} (halo {self.slabs.halo:.3g} m); PPE: {self.pcg_name()} across ranks")

    def pcg_name(self) -> str:
        return "CG with a rank-local multigrid (hybrid cycle)" if self.mg is not None else "Jacobi-CG"

    def ppe_key(self) -> str:
        """The solve across ranks, for ``summary.json``."""
        return "multigrid-cg across ranks" if self.mg is not None else "jacobi-cg across ranks"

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
        w.stage_ppe(dt, solve=self._solve)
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

    def _sum(self, *values) -> np.ndarray:
        from mpi4py import MPI

        out = np.empty(len(values))
        with exchange("CG reduction"):
            self.comm.Allreduce(np.asarray(values, np.float64), out, op=MPI.SUM)
        return out

    def _halo(self, vec: np.ndarray, rank_of: np.ndarray):
        """The owners' values of ``vec`` (rank space) at this rank's ghosts."""
        sends = self.slabs.sends
        payload = [(idx, vec[rank_of[idx]]) if len(idx) and s != self.slabs.rank else None
                   for s, idx in enumerate(sends)]
        with exchange("CG halo exchange"):
            got = self.comm.alltoall(payload)
        for g in got:
            if g is not None:
                vec[rank_of[g[0]]] = g[1]

    def _preconditioner(self, own, inv_diag, slot_flag, slot_rank, perm, dirichlet):
        """z = M r over the owned rows (rank space ``own``): Jacobi, or the rank-local multigrid built on this
        step's system with every row this rank does not own held out of the aggregates."""
        if self.mg is None:
            return lambda r: inv_diag * r
        ppe, n = self.water.ppe, self.slabs.n
        local = dirichlet.numpy().copy()
        local[:n][~self.slabs.owned] = 1
        self._mg_dirichlet.assign(local)
        self.mg.setup(slot_flag, slot_rank, perm, self._mg_dirichlet, ppe.ell_cols, ppe.ell_vals, ppe.ell_len,
                      ppe.diag_r, ppe.inv_diag_r)
        full = np.zeros(self._mg_r.shape[0], np.float32)  # the rows of other ranks stay 0: a block of M

        def apply(r):
            full[own] = r
            self._mg_r.assign(full)
            self.mg.apply(self._mg_r, self._mg_z)
            return self._mg_z.numpy()[own].astype(np.float64)

        return apply

    def _solve(self, slot_flag, slot_rank, perm, dirichlet, pressure):
        """PCG over the owned rows of the assembled system; P of the owned particles (the hook of
        ``IsphSolver.stage_ppe``)."""
        ppe = self.water.ppe
        rank_of = self.water.rank_of.numpy()
        own = rank_of[np.flatnonzero(self.slabs.owned)]
        cols, vals = ppe.ell_cols.numpy()[:, own], ppe.ell_vals.numpy()[:, own].astype(np.float64)
        vals[np.arange(cols.shape[0])[:, None] >= ppe.ell_len.numpy()[own][None, :]] = 0.0
        diag = ppe.diag_r.numpy()[own].astype(np.float64)
        inv_diag = ppe.inv_diag_r.numpy()[own].astype(np.float64)
        b = ppe.rhs_r.numpy()[own].astype(np.float64)
        x = ppe.x_r.numpy().astype(np.float64)
        self._halo(x, rank_of)
        precondition = self._preconditioner(own, inv_diag, slot_flag, slot_rank, perm, dirichlet)

        def matvec(v):
            return diag * v[own] + (vals * v[cols]).sum(axis=0)

        r = b - matvec(x)
        z = precondition(r)
        d = np.zeros_like(x)
        d[own] = z
        bb, rr, rz = self._sum(b @ b, r @ r, r @ z)
        tol2 = (ppe.tol ** 2) * bb
        it = 0
        while rr > tol2 and it < ppe.maxiter:
            self._halo(d, rank_of)
            q = matvec(d)
            alpha = rz / self._sum(d[own] @ q)[0]
            x[own] += alpha * d[own]
            r -= alpha * q
            z = precondition(r)
            rr, rz_new = self._sum(r @ r, r @ z)
            d[own] = z + (rz_new / rz) * d[own]
            rz = rz_new
            it += 1
        self.cg_iterations += it
        p = pressure.numpy()
        p[perm.numpy()[own]] = x[own].astype(np.float32)
        if not pressure.device.is_cpu:
            pressure.assign(p)
        rel = float(np.sqrt(rr / bb)) if bb > 0 else 0.0
        wp.launch(pcgk.record_cg_host, dim=1, inputs=[int(it), rel, int(rr <= tol2), ppe.stats_i, ppe.stats_f],
                  device=self.water.device)

    def sync(self):
        """The whole phase onto every rank; the guard flags and the overflow counters reduced."""
        self.slabs.gather()
        reduce_flags(self.comm, self.sim.status, (self.water.nl_overflow, self.water.ppe.overflow))

    def stats(self) -> dict:
        return {"ranks": self.size, **self.slabs.stats(), "ppe": self.ppe_key()}

    def after_load(self):
        self.slabs.reset()
