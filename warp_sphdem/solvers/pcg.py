"""Host side of the fused Jacobi-CG (``kernels/ppe_cg.py``): scratch vectors, launch shape, the loop.

``FusedCG(n, device, tol, maxiter).solve(cols, vals, row_len, diag, inv_diag, b, x)`` solves K x = b for
the ranked ELL matrix of ``kernels.ppe`` with x as the warm start, stopping when |r| <= tol |b| (Warp's
``cg`` with ``atol = 0``, the same stopping rule) or after ``maxiter`` iterations. It launches only, with
no host read on CUDA (``wp.capture_while`` on the device-side condition), so it can be captured inside
the ISPH step's graph. ``record(stats_i, stats_f)`` accumulates the iteration statistics on the device.
It replaces ``warp.optim.linear.cg`` because it is faster where it matters, measured in the same run
(``tools/bench.py --coupled-variants warpcg``, bench/NOTES.md); ``IsphSolver(cg_impl="warp")`` keeps
Warp's solver for that comparison. ``method``: ``"standard"`` (three launches per iteration, the default),
``"cgcg"`` (Chronopoulos & Gear 1989, two launches) or ``"persistent"`` (one launch per solve, at most one
block per SM so that a grid barrier can stand in for the launch boundaries; for small systems, where an
iteration costs launch latency rather than bytes).
"""

import warp as wp

from warp_sphdem.kernels.solvers import pcg as k

BLOCK_DIM = 256


class FusedCG:
    METHODS = ("standard", "cgcg", "persistent")

    def __init__(self, n: int, device, tol: float, maxiter: int, block_dim: int = BLOCK_DIM,
                 method: str = "standard", blocks: int | None = None):
        if method not in self.METHODS:
            raise ValueError(f"method must be one of {self.METHODS}, got {method!r}")
        self.method = method
        self.n = n = max(int(n), 1)
        self.device = dev = wp.get_device(device)
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        # tiles run one thread per block on the CPU; one block there walks all rows in order
        self.block_dim = int(block_dim) if dev.is_cuda else 1
        self.blocks = min((n + self.block_dim - 1) // self.block_dim, k.MAX_BLOCKS) if dev.is_cuda else 1
        if method == "persistent" and dev.is_cuda:
            # the grid barrier needs every block resident at once: at most one block per SM
            self.blocks = min(self.blocks, int(dev.sm_count))
        if blocks is not None and method == "persistent" and not dev.is_cuda and int(blocks) != 1:
            raise ValueError("the persistent CG runs one block on the CPU (its grid barrier needs concurrent blocks)")
        if blocks is not None:
            # tests: several blocks on the CPU run in order, so a block reading a scalar that block 0 of the
            # same launch writes sees the new value there (a race a GPU may hide)
            self.blocks = int(blocks)
        self.r = wp.zeros(n, dtype=float, device=dev)
        self.z = wp.zeros(n, dtype=float, device=dev)
        self.p = wp.zeros((2, n) if method == "persistent" else n, dtype=float, device=dev)
        self.q = wp.zeros(n, dtype=float, device=dev)
        self.s = wp.zeros(n if method == "cgcg" else 1, dtype=float, device=dev)
        self.part = wp.zeros((4, self.blocks), dtype=float, device=dev)
        self.bar = wp.zeros(2, dtype=wp.int32, device=dev)  # grid barrier: arrivals, generation (persistent)
        self.sc = wp.zeros(8, dtype=float, device=dev)
        self.it_cond = wp.zeros(3, dtype=wp.int32, device=dev)

    def device_bytes(self) -> int:
        return sum(a.capacity for a in (self.r, self.z, self.p, self.q, self.s, self.part, self.sc, self.it_cond,
                                        self.bar))

    def _tiled(self, kernel, inputs, blocks=None):
        wp.launch_tiled(kernel, dim=[self.blocks if blocks is None else blocks], inputs=inputs,
                        block_dim=self.block_dim, device=self.device)

    def solve(self, cols, vals, row_len, diag, inv_diag, b, x):
        n, g = self.n, self.blocks
        if self.method == "persistent":
            self._tiled(k.cg_persistent, [cols, vals, row_len, diag, inv_diag, b, x, n, g, self.tol, self.maxiter,
                                          self.r, self.z, self.p, self.q, self.part, self.bar, self.sc, self.it_cond])
            return
        self._tiled(k.cg_start, [cols, vals, row_len, diag, inv_diag, b, x, n, g, self.r, self.z, self.p, self.part])
        self._tiled(k.cg_start_finish, [self.part, g, self.tol, self.maxiter, self.sc, self.it_cond], blocks=1)
        if self.method == "cgcg":
            # r and u (here z) from cg_start; w (here q) = K u and the first partials, then update / product
            self._tiled(k.cgcg_product, [cols, vals, row_len, diag, self.z, self.r, n, g, self.q, self.part, self.sc,
                                         self.it_cond])

            def cg_iteration():
                self._tiled(k.cgcg_update, [inv_diag, self.q, n, g, self.maxiter, self.part, self.sc, self.it_cond,
                                            self.p, self.s, x, self.r, self.z])
                self._tiled(k.cgcg_product, [cols, vals, row_len, diag, self.z, self.r, n, g, self.q, self.part,
                                             self.sc, self.it_cond])

            wp.capture_while(self.it_cond[1:2], cg_iteration)
            self._tiled(k.cgcg_residual, [self.part, g, self.sc], blocks=1)
            return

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
