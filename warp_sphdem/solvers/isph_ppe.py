"""The linear system of the water solver's PPE (paper eq. 19) and the conjugate gradients that solve it.

:class:`PpeSystem` holds K P = b in rank space (the water particles numbered in cell order), as
``kernels.solvers.isph.ppe.ppe_assemble`` writes it: b, diag K, 1/diag K, the warm start and the slot-major
ELL off-diagonal entries. :meth:`PpeSystem.solve` solves it to ``water.ppe_tolerance`` relative to |b|, at
most ``water.ppe_max_iterations`` iterations, preconditioned as ``water.ppe_preconditioner`` says:

- "jacobi": :class:`~warp_sphdem.solvers.pcg.FusedCG`, three launches per iteration;
- "multigrid": ``warp.optim.linear.cg`` with one cycle of
  :class:`~warp_sphdem.solvers.multigrid.AggregationMultigrid` as M (iterations nearly independent of
  size, but ~25 launches an iteration);
- "auto": the multigrid from ``MULTIGRID_MIN_ROWS_CUDA`` rows on a GPU and ``MULTIGRID_MIN_ROWS_CPU`` on
  the CPU, Jacobi below (where a Jacobi iteration costs less than the launches of a cycle). The multigrid
  runs the hybrid cycle on the CPU and from ``MULTIGRID_HYBRID_MIN_ROWS_CUDA`` rows on a GPU, the V-cycle
  below (where the cycle's launches, not its passes over the fine matrix, set its cost).

On CUDA the stopping test runs on the device (``wp.capture_while``), so the solve is captured with the
step; Warp's CG on the CPU checks the residual on the host every iteration (CPU kernels are synchronous, so
the read stalls nothing). Iterations and final residual are accumulated in device arrays that
:meth:`PpeSystem.stats` reads.
"""

from __future__ import annotations

import inspect

import numpy as np
import warp as wp
from warp.optim.linear import LinearOperator, cg

from warp_sphdem.kernels.solvers import pcg as pcgk
from warp_sphdem.kernels.solvers.isph import ppe as ppek
from warp_sphdem.solvers.multigrid import AggregationMultigrid
from warp_sphdem.solvers.pcg import FusedCG

__all__ = ["PpeSystem", "PRECONDITIONERS", "choose_preconditioner", "choose_cycle"]

PRECONDITIONERS = ("multigrid", "jacobi")
# "auto" on the CPU: the multigrid step is ahead from ~4,400 rows (dam break, tolerances 1e-6 and 1e-4)
MULTIGRID_MIN_ROWS_CPU = 4_000
# "auto" on a GPU: Jacobi-CG leads at 1.9e5 rows of the dam break at 1e-6, the multigrid from 3.9e5
MULTIGRID_MIN_ROWS_CUDA = 300_000
# the hybrid cycle on a GPU from here (needs 1.4x the iterations at 0.56x the cost each at 4e6 rows)
MULTIGRID_HYBRID_MIN_ROWS_CUDA = 1_000_000
# warp.optim.linear.cg renamed use_cuda_graph to use_graph (1.20 warns, 1.24 drops the old name)
_CG_GRAPH_KW = "use_graph" if "use_graph" in inspect.signature(cg).parameters else "use_cuda_graph"


def choose_preconditioner(setting: str, rows: int, is_cuda: bool, *, min_rows_cpu: int = MULTIGRID_MIN_ROWS_CPU,
                          min_rows_cuda: int = MULTIGRID_MIN_ROWS_CUDA) -> str:
    """``water.ppe_preconditioner`` resolved for a system of ``rows`` rows on the CPU or a GPU."""
    if setting not in ("auto",) + PRECONDITIONERS:
        raise ValueError(f"preconditioner must be one of {('auto',) + PRECONDITIONERS}, got {setting!r}")
    if setting != "auto":
        return setting
    return "multigrid" if rows >= (min_rows_cuda if is_cuda else min_rows_cpu) else "jacobi"


def choose_cycle(rows: int, is_cuda: bool, *, hybrid_min_rows_cuda: int = MULTIGRID_HYBRID_MIN_ROWS_CUDA) -> str:
    """The multigrid cycle (``multigrid.CYCLES``) for ``rows`` rows on the CPU or a GPU."""
    return "hybrid" if not is_cuda or rows >= hybrid_min_rows_cuda else "v"


class PpeSystem:
    """``PpeSystem(water, n, grid, device, capacity)``: ``water`` the scene's ``water`` table, ``n`` the
    water particles (rows), ``grid`` the solver's neighbour grid (the multigrid's level 1), ``capacity``
    the ELL entries a row. ``multigrid_cycle`` forces the cycle (tests); None picks it by device and size."""

    def __init__(self, water, n: int, grid, device, capacity: int, *, multigrid_cycle: str | None = None):
        self.device = dev = wp.get_device(device)
        self.n = n
        m = max(n, 1)
        self.capacity = capacity
        self.rhs_r = wp.zeros(m, dtype=float, device=dev)
        self.diag_r = wp.ones(m, dtype=float, device=dev)
        self.inv_diag_r = wp.ones(m, dtype=float, device=dev)
        self.x_r = wp.zeros(m, dtype=float, device=dev)
        self.ell_cols = wp.zeros((capacity, m), dtype=wp.int32, device=dev)
        self.ell_vals = wp.zeros((capacity, m), dtype=float, device=dev)
        self.ell_len = wp.zeros(m, dtype=wp.int32, device=dev)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=dev)
        self.stats_i = wp.zeros(5, dtype=wp.int32, device=dev)
        self.stats_f = wp.zeros(2, dtype=float, device=dev)
        self.tol = float(water.ppe_tolerance)
        self.maxiter = int(water.ppe_max_iterations)
        self._check_every = 0 if dev.is_cuda else 1
        self.preconditioner = choose_preconditioner(water.ppe_preconditioner, n, dev.is_cuda)
        self.mg = self._fcg = self._cg = None
        if self.preconditioner == "multigrid":
            cycle = multigrid_cycle or choose_cycle(n, dev.is_cuda)
            self.mg = AggregationMultigrid(grid, m, dev, cycle=cycle)
            A = LinearOperator(shape=(m, m), dtype=wp.float32, device=dev, matvec=self._matvec)
            M = LinearOperator(shape=(m, m), dtype=wp.float32, device=dev, matvec=self.mg.matvec)
            self._cg = cg(A, self.rhs_r, self.x_r, tol=self.tol, atol=0.0, maxiter=self.maxiter, M=M,
                          check_every=self._check_every, run=False, **{_CG_GRAPH_KW: True})
        else:
            self._fcg = FusedCG(m, dev, self.tol, self.maxiter)

    @property
    def assembly_outputs(self) -> list:
        """The arrays ``ppe_assemble`` writes, in its argument order from ``capacity`` on."""
        return [self.capacity, self.ell_cols, self.ell_vals, self.ell_len, self.overflow, self.rhs_r, self.diag_r,
                self.inv_diag_r, self.x_r]

    def _matvec(self, x, y, z, alpha, beta):
        wp.launch(pcgk.ell_matvec, dim=max(self.n, 1),
                  inputs=[self.ell_cols, self.ell_vals, self.ell_len, self.diag_r, x, y, z, float(alpha), float(beta)],
                  device=self.device)

    def solve(self, slot_flag, slot_rank, perm, dirichlet, pressure):
        """Solve the assembled system from its warm start, write P to ``pressure`` (particle order) and
        record the iterations. ``slot_flag``, ``slot_rank``, ``perm``: this step's ranks (the multigrid's
        aggregates), ``dirichlet``: the rows held at P = 0."""
        if self.mg is not None:
            self.mg.setup(slot_flag, slot_rank, perm, dirichlet, self.ell_cols, self.ell_vals, self.ell_len,
                          self.diag_r, self.inv_diag_r)
        if self._fcg is not None:
            self._fcg.solve(self.ell_cols, self.ell_vals, self.ell_len, self.diag_r, self.inv_diag_r, self.rhs_r,
                            self.x_r)
        else:
            out = self._cg()
        wp.launch(ppek.from_rank_space, dim=self.n, inputs=[perm, self.x_r, pressure], device=self.device)
        if self._fcg is not None:
            self._fcg.record(self.stats_i, self.stats_f)
        elif self._check_every > 0:
            it, err, atol = out
            bnorm = atol / self.tol if self.tol > 0 else 1.0
            rel = err / bnorm if bnorm > 0 else 0.0
            wp.launch(pcgk.record_cg_host, dim=1, inputs=[int(it), float(rel), int(err <= atol), self.stats_i,
                                                          self.stats_f], device=self.device)
        else:
            it, r2, a2 = out
            wp.launch(pcgk.record_cg_device, dim=1, inputs=[it, r2, a2, self.tol, self.stats_i, self.stats_f],
                      device=self.device)

    def dense_operator(self, perm):
        """(K, b) of the last assembled system in particle order as float64 numpy arrays (tests, small n)."""
        n = self.n
        p = perm.numpy()[:n]
        cols, vals, ln = self.ell_cols.numpy(), self.ell_vals.numpy(), self.ell_len.numpy()
        Kr = np.diag(self.diag_r.numpy()[:n].astype(np.float64))
        for r in range(n):
            for k in range(ln[r]):
                Kr[r, cols[k, r]] += vals[k, r]
        K = np.zeros_like(Kr)
        K[np.ix_(p, p)] = Kr
        b = np.zeros(n)
        b[p] = self.rhs_r.numpy()[:n]
        return K, b

    def stats(self) -> dict:
        """The iteration statistics since the last :meth:`reset_stats` (host reads)."""
        si = self.stats_i.numpy()
        sf = self.stats_f.numpy()
        steps = int(si[0])
        return {
            "ppe_steps": steps,
            "cg_iterations_mean": float(si[1]) / steps if steps else 0.0,
            "cg_iterations_max": int(si[2]),
            "cg_unconverged_steps": int(si[3]),
            "cg_iterations_last": int(si[4]),
            "cg_residual_rel_max": float(sf[0]),
            "cg_residual_rel_last": float(sf[1]),
            "cg_tolerance": self.tol,
            "ell_overflow": int(self.overflow.numpy()[0]),
        }

    def reset_stats(self):
        self.stats_i.zero_()
        self.stats_f.zero_()

    def device_bytes(self) -> int:
        arrs = [self.rhs_r, self.diag_r, self.inv_diag_r, self.x_r, self.ell_cols, self.ell_vals, self.ell_len,
                self.overflow, self.stats_i, self.stats_f]
        total = sum(int(a.capacity) for a in arrs)
        if self.mg is not None:
            total += self.mg.bytes()
        if self._fcg is not None:
            return total + self._fcg.device_bytes()
        for name in ("_r_and_z_buf", "_p_and_Ap", "_residuals"):
            a = getattr(self._cg, name, None)
            if a is not None:
                total += int(a.capacity)
        return total
