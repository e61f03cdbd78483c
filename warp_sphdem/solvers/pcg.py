"""Host side of the Jacobi-preconditioned CG of ``kernels.solvers.pcg``: scratch vectors, launch shape, the loop.

``FusedCG(n, device, tol, maxiter).solve(cols, vals, row_len, diag, inv_diag, b, x)`` solves K x = b for
the ranked ELL matrix with x as the warm start, stopping when |r| <= tol |b| (``warp.optim.linear.cg``'s
rule with ``atol = 0``) or after ``maxiter`` iterations. It launches only, with no host read on CUDA
(``wp.capture_while`` on the device-side condition), so it can be captured inside the ISPH step's graph.
``record(stats_i, stats_f)`` accumulates the iteration statistics on the device.

Why not ``warp.optim.linear.cg`` with its diagonal preconditioner: that runs each iteration as ~10 graph
nodes where this runs three, and on the CPU it checks the residual on the host every iteration and runs
its tiled dots one thread per tile; Warp's CG stays in use where the preconditioner is the multigrid
cycle (``warp_sphdem.solvers.isph_ppe``).
"""

import warp as wp

from warp_sphdem.kernels.solvers import pcg as k

__all__ = ["FusedCG", "BLOCK_DIM"]

BLOCK_DIM = 256


class FusedCG:
    def __init__(self, n: int, device, tol: float, maxiter: int, block_dim: int = BLOCK_DIM,
                 blocks: int | None = None):
        self.n = n = max(int(n), 1)
        self.device = dev = wp.get_device(device)
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        # tiles run one thread per block on the CPU; one block there walks all rows in order
        self.block_dim = int(block_dim) if dev.is_cuda else 1
        self.blocks = min((n + self.block_dim - 1) // self.block_dim, k.MAX_BLOCKS) if dev.is_cuda else 1
        if blocks is not None:
            # tests: several blocks on the CPU run in order, so a block reading a scalar that block 0 of the
            # same launch writes sees the new value there (a race a GPU may hide)
            self.blocks = int(blocks)
        self.r = wp.zeros(n, dtype=float, device=dev)
        self.z = wp.zeros(n, dtype=float, device=dev)
        self.p = wp.zeros(n, dtype=float, device=dev)
        self.q = wp.zeros(n, dtype=float, device=dev)
        self.part = wp.zeros((3, self.blocks), dtype=float, device=dev)
        self.sc = wp.zeros(4, dtype=float, device=dev)
        self.it_cond = wp.zeros(2, dtype=wp.int32, device=dev)

    def device_bytes(self) -> int:
        return sum(a.capacity for a in (self.r, self.z, self.p, self.q, self.part, self.sc, self.it_cond))

    def _tiled(self, kernel, inputs, blocks=None):
        wp.launch_tiled(kernel, dim=[self.blocks if blocks is None else blocks], inputs=inputs,
                        block_dim=self.block_dim, device=self.device)

    def solve(self, cols, vals, row_len, diag, inv_diag, b, x):
        n, g = self.n, self.blocks
        self._tiled(k.cg_start, [cols, vals, row_len, diag, inv_diag, b, x, n, g, self.r, self.z, self.p, self.part])
        self._tiled(k.cg_start_finish, [self.part, g, self.tol, self.maxiter, self.sc, self.it_cond], blocks=1)

        def iteration():
            self._tiled(k.cg_product, [cols, vals, row_len, diag, self.p, n, g, self.q, self.part, self.sc])
            self._tiled(k.cg_update, [inv_diag, self.p, self.q, n, g, self.sc, x, self.r, self.z, self.part])
            self._tiled(k.cg_direction, [self.z, n, g, self.maxiter, self.part, self.p, self.sc, self.it_cond])

        wp.capture_while(self.it_cond[1:2], iteration)

    def record(self, stats_i, stats_f):
        wp.launch(k.cg_record, dim=1, inputs=[self.it_cond, self.sc, self.tol, stats_i, stats_f], device=self.device)

    def iterations(self) -> int:
        """Iterations of the last solve (a host read: diagnostics only)."""
        return int(self.it_cond.numpy()[0])
