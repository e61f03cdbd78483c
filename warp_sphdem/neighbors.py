"""Host side of the neighbour grid (see :mod:`warp_sphdem.kernels.neighbors`)."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.kernels import neighbors as nk

__all__ = ["NeighborGrid", "DEFAULT_MAX_CELLS"]

DEFAULT_MAX_CELLS = 1 << 22  # 4 Mi cells: 32 MiB of ranges, whatever the domain


class NeighborGrid:
    """Uniform grid over ``[lo, hi]`` with cells at least ``cell_size`` wide, for up to ``capacity`` particles.

    ``build(x, active)`` sorts particles by cell (radix sort) and records each cell's range of sorted
    slots; it launches a fixed sequence of kernels with no host synchronisation, so it can sit inside a
    captured CUDA graph. ``grid.view`` is the :class:`Grid` struct that kernels take.
    """

    def __init__(self, lo, hi, cell_size: float, capacity: int, *, device=None,
                 max_cells: int | None = None, margin_cells: int = 1):
        if cell_size <= 0.0 or not math.isfinite(cell_size):
            raise ValueError(f"cell_size must be a positive length in m, got {cell_size}")
        self.device = wp.get_device(device)
        if max_cells is None:
            # every build clears and scans all cells: keep them in proportion to the particles
            max_cells = min(DEFAULT_MAX_CELLS, max(1 << 12, 16 * int(capacity)))
        lo = np.asarray(lo, dtype=np.float64) - margin_cells * cell_size
        hi = np.asarray(hi, dtype=np.float64) + margin_cells * cell_size
        extent = np.maximum(hi - lo, cell_size)
        cell = float(cell_size)
        dims = np.maximum(np.ceil(extent / cell), 1)
        if float(np.prod(dims)) > max_cells:  # float: the product of a huge box overflows int64
            # enlarge cells until the box fits the cap: the query stays exact, memory stays bounded
            cell *= (float(np.prod(dims)) / max_cells) ** (1.0 / 3.0)
            dims = np.maximum(np.ceil(extent / cell), 1)
            while float(np.prod(dims)) > max_cells:
                cell *= 1.01
                dims = np.maximum(np.ceil(extent / cell), 1)
        dims = dims.astype(np.int64)
        self.cell_size = cell
        self.dims = tuple(int(d) for d in dims)
        self.cell_count = int(np.prod(dims))
        self.capacity = int(capacity)
        n2 = max(2 * self.capacity, 2)
        self.keys = wp.zeros(n2, dtype=wp.int32, device=self.device)
        self.values = wp.zeros(n2, dtype=wp.int32, device=self.device)
        self.cell_start = wp.zeros(self.cell_count, dtype=wp.int32, device=self.device)
        self.cell_end = wp.zeros(self.cell_count, dtype=wp.int32, device=self.device)
        self.cell_counts = wp.zeros(self.cell_count, dtype=wp.int32, device=self.device)
        v = nk.Grid()
        v.lo = wp.vec3(*lo.astype(np.float32))
        v.inv_cell = 1.0 / cell
        v.dims = wp.vec3i(*self.dims)
        v.cell_start = self.cell_start
        v.cell_end = self.cell_end
        v.sorted_ids = self.values
        self.view = v
        self._all_active = None

    @property
    def bytes(self) -> int:
        return 4 * (self.keys.size + self.values.size + 3 * self.cell_count)

    def build(self, x: wp.array, active: wp.array | None = None, count: int | None = None):
        n = x.shape[0] if count is None else int(count)
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the grid capacity {self.capacity}")
        if active is None:
            if self._all_active is None or self._all_active.shape[0] < n:
                self._all_active = wp.ones(max(n, 1), dtype=wp.int32, device=self.device)
            active = self._all_active
        self.cell_counts.zero_()
        if n > 0:
            wp.launch(nk.assign_cells, dim=n, inputs=[self.view, x, active, self.cell_count, self.keys, self.values],
                      device=self.device)
            wp.utils.radix_sort_pairs(self.keys, self.values, n)
            wp.launch(nk.cell_histogram, dim=n, inputs=[self.keys, self.cell_count, self.cell_counts],
                      device=self.device)
        # exclusive scan: empty cells get start == end, and x-adjacent cells of a row are contiguous
        wp.utils.array_scan(self.cell_counts, self.cell_start, inclusive=False)
        wp.launch(nk.cell_ends, dim=self.cell_count, inputs=[self.cell_start, self.cell_counts, self.cell_end],
                  device=self.device)
        return self

    def count_neighbors(self, x: wp.array, radius: float, active: wp.array | None = None) -> wp.array:
        n = x.shape[0]
        if active is None:
            active = self._all_active if self._all_active is not None and self._all_active.shape[0] >= n else \
                wp.ones(max(n, 1), dtype=wp.int32, device=self.device)
        counts = wp.zeros(max(n, 1), dtype=wp.int32, device=self.device)
        if n:
            if radius > self.cell_size * (1.0 + 1e-6):
                raise ValueError(f"query radius {radius} m exceeds the cell size {self.cell_size} m")
            wp.launch(nk.count_neighbors, dim=n, inputs=[self.view, x, active, float(radius), counts],
                      device=self.device)
        return counts
