"""Aggregation multigrid preconditioner for the ranked PPE (host side; kernels in ``kernels.solvers.multigrid``).

Jacobi-preconditioned CG needs a number of iterations that grows with the linear size of the water body;
one cycle over the neighbour grid's cells (level 1) and their 2 x 2 x 2 groupings (levels 2, 3, ... down
to a few cells) as its preconditioner makes the count nearly independent of size, at the cost of the
coarse levels' passes and launches per iteration (hence ``water.ppe_preconditioner = "auto"`` picks it
only from a size on; ``warp_sphdem.solvers.isph_ppe``).

The cycle is a symmetric positive definite operator (see the kernels' docstring), so it serves as the
preconditioner ``M`` of ``warp.optim.linear.cg``; with it the solve stays on the device (capture_while)
and inside the step's CUDA graph. The hierarchy is rebuilt every PPE solve (the particles move), in
``2 + levels`` launches without host synchronisation.

Parameters, chosen on the dam-break PPEs and not tuned per scene: damping ``omega`` = 0.8 (the Jacobi
smoother's; < 2 / lambda_max(D^-1 K) keeps the cycle positive definite), coarse-correction scale 1.5
(1.3-1.7 give the same counts within one iteration), coarsening down to at most ``coarsest_cells`` cells,
``coarsest_sweeps`` = 2 Jacobi sweeps there (more change nothing measurable once the coarsest grid has a
few cells).

Cycles (``CYCLES``): "v" is the V(1,1) cycle from the fine level (pre- and post-smoothing on the ELL rows:
two passes over the matrix per application besides CG's own product). "hybrid" adds the fine level's
Jacobi step and the V-cycle of the coarse levels, M = w D^-1 + P V_c P^T (a sum of two symmetric positive
definite operators, so a valid CG preconditioner): no pass over the ELL matrix inside M, at the price of
more iterations; it wins once the fine passes, not the launches, dominate a cycle's cost.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warp_sphdem.kernels.solvers import multigrid as mgk
from warp_sphdem.kernels.solvers import pcg as pcgk
from warp_sphdem.kernels.solvers import multigrid_block as mgb

__all__ = ["AggregationMultigrid", "CYCLES"]

CYCLES = ("v", "hybrid")


class AggregationMultigrid:
    def __init__(self, grid, n_rows: int, device, *, omega: float = 0.8, scale: float = 1.5,
                 coarsest_cells: int = 8, coarsest_sweeps: int = 2, max_levels: int = 16, cycle: str = "v"):
        if cycle not in CYCLES:
            raise ValueError(f"cycle must be one of {CYCLES}, got {cycle!r}")
        self.cycle = cycle
        self.device = dev = wp.get_device(device)
        self.grid = grid
        self.n = int(n_rows)
        self.omega, self.scale = float(omega), float(scale)
        self.coarsest_sweeps = max(1, int(coarsest_sweeps))
        m = max(self.n, 1)
        self.cell_of_rank = wp.full(m, -1, dtype=wp.int32, device=dev)
        self.res0 = wp.zeros(m, dtype=float, device=dev)
        self.y0 = wp.zeros(m, dtype=float, device=dev)
        c1 = grid.cell_count
        self.rank_lo = wp.zeros(c1, dtype=wp.int32, device=dev)
        self.rank_hi = wp.zeros(c1, dtype=wp.int32, device=dev)
        dims = tuple(int(d) for d in grid.dims)
        self.levels = []
        while True:
            cells = int(np.prod(dims))
            self.levels.append({
                "dims": wp.vec3i(*dims), "cells": cells,
                "a": wp.zeros((mgk.STENCIL, cells), dtype=float, device=dev),
                "inv_d": wp.zeros(cells, dtype=float, device=dev),
                "r": wp.zeros(cells, dtype=float, device=dev),
                "x": wp.zeros(cells, dtype=float, device=dev),
            })
            if cells <= coarsest_cells or len(self.levels) >= max_levels:
                break
            dims = tuple((d + 1) // 2 for d in dims)
        self.x_spare = wp.zeros(self.levels[-1]["cells"], dtype=float, device=dev)
        self._ell = None

    @property
    def sizes(self) -> list[int]:
        """Rows per level, the PPE's first (coarse levels count every cell of their grid, empty ones too)."""
        return [self.n] + [lv["cells"] for lv in self.levels]

    def bytes(self) -> int:
        b = 4 * (3 * max(self.n, 1) + 2 * self.levels[0]["cells"] + self.x_spare.shape[0])
        return b + sum(4 * lv["cells"] * (mgk.STENCIL + 3) for lv in self.levels)

    def setup(self, slot_flag, slot_rank, perm, dirichlet, cols, vals, row_len, diag, inv_diag):
        """Aggregates of this step's ranks and the Galerkin coarse operators of this PPE (K = ELL + diag)."""
        dev, g = self.device, self.grid
        self._ell = (cols, vals, row_len, diag, inv_diag)
        self.cell_of_rank.fill_(-1)
        l1 = self.levels[0]
        wp.launch(mgk.cell_rank_ranges, dim=l1["cells"], inputs=[g.cell_start, g.cell_end, slot_flag, slot_rank,
                                                                  perm, dirichlet, self.rank_lo, self.rank_hi, self.cell_of_rank],
                  device=dev)
        wp.launch_tiled(mgb.galerkin_fine_block, dim=[l1["cells"]],
                        inputs=[self.rank_lo, self.rank_hi, self.cell_of_rank, cols, vals, row_len, diag, l1["dims"],
                                l1["a"], l1["inv_d"]], block_dim=mgb.GALERKIN_BLOCK, device=dev)
        for f, c in zip(self.levels[:-1], self.levels[1:]):
            wp.launch(mgk.galerkin_coarsen, dim=c["cells"], inputs=[f["a"], f["dims"], c["dims"], c["a"], c["inv_d"]],
                      device=dev)

    def apply(self, r: wp.array, z: wp.array):
        """z = M r, one cycle (r and z in rank space, distinct arrays)."""
        dev, w, s = self.device, self.omega, self.scale
        cols, vals, row_len, diag, inv_diag = self._ell
        n = self.n
        lv = self.levels
        hybrid = self.cycle == "hybrid"
        if not hybrid:  # res0 = r - K x for the pre-smoothed x = w D^-1 r (held in z until the post-smoothing)
            wp.launch(mgk.fine_jacobi, dim=n, inputs=[inv_diag, w, r, z], device=dev)
            wp.launch(pcgk.ell_matvec, dim=n, inputs=[cols, vals, row_len, diag, z, r, self.res0, -1.0, 1.0],
                      device=dev)
        wp.launch(mgk.restrict_fine, dim=lv[0]["cells"], inputs=[self.rank_lo, self.rank_hi, self.cell_of_rank,
                                                                   r if hybrid else self.res0, lv[0]["r"]],
                  device=dev)
        for f, c in zip(lv[:-1], lv[1:]):
            wp.launch(mgk.coarse_down, dim=c["cells"], inputs=[f["a"], f["inv_d"], f["dims"], w, f["r"], c["dims"],
                                                                c["r"]], device=dev)
        last = lv[-1]
        cur, other = last["x"], self.x_spare
        for k in range(self.coarsest_sweeps):
            wp.launch(mgk.coarsest_sweep, dim=last["cells"], inputs=[last["a"], last["inv_d"], last["dims"], w,
                                                                      last["r"], cur, int(k == 0), other], device=dev)
            cur, other = other, cur
        e = cur
        for f, c in zip(reversed(lv[:-1]), reversed(lv[1:])):
            wp.launch(mgk.coarse_up, dim=f["cells"], inputs=[f["a"], f["inv_d"], f["dims"], w, s, f["r"], e, c["dims"],
                                                              f["x"]], device=dev)
            e = f["x"]
        if hybrid:  # z = w D^-1 r + P e_1 (the coarse correction unscaled: 1.0 and 1.5 within one iteration)
            wp.launch(mgk.fine_prolong, dim=n, inputs=[self.cell_of_rank, inv_diag, w, 1.0, r, e, z], device=dev)
            return
        wp.launch(mgk.fine_prolong, dim=n, inputs=[self.cell_of_rank, inv_diag, w, s, r, e, self.y0], device=dev)
        wp.launch(mgk.fine_postsmooth, dim=n, inputs=[cols, vals, row_len, diag, inv_diag, w, r, self.y0, z],
                  device=dev)

    def matvec(self, x, y, z, alpha, beta):
        """``warp.optim.linear.LinearOperator`` form, z = alpha M x + beta y, as CG calls it (alpha 1, beta 0)."""
        if alpha != 1.0 or beta != 0.0:
            raise NotImplementedError("the multigrid preconditioner is applied as z = M x only")
        self.apply(x, z)
