"""Neighbour grid against brute force."""

import numpy as np
import pytest
import warp as wp

from warp_sphdem.neighbors import NeighborGrid


def brute_counts(x, r):
    x = x.astype(np.float64)
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    return (d2 <= r * r).sum(1) - 1


def grid_counts(x, r, lo, hi, device, active=None, **kw):
    g = NeighborGrid(lo, hi, r, max(len(x), 1), device=device, **kw)
    xa = wp.array(x.astype(np.float32) if len(x) else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=device)
    act = None
    if active is not None:
        act = wp.array(active.astype(np.int32), dtype=wp.int32, device=device)
    g.build(xa, act, count=len(x))
    if len(x) == 0:
        return np.zeros(0, np.int64), g
    return g.count_neighbors(xa, r, act).numpy()[: len(x)], g


def test_random_points_with_negative_coordinates(device):
    rng = np.random.default_rng(1)
    x = rng.uniform(-2.0, -0.5, size=(1500, 3)).astype(np.float32)
    c, _ = grid_counts(x, 0.15, [-2, -2, -2], [-0.5, -0.5, -0.5], device)
    np.testing.assert_array_equal(c, brute_counts(x, 0.15))


def test_points_on_cell_borders():
    # lattice exactly on cell borders, spacing = radius: each point sees its 6 face neighbours
    s = 0.25
    ax = np.arange(-1.0, 1.0 + 1e-9, s)
    x = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    c, _ = grid_counts(x, s * 1.0001, [-1, -1, -1], [1, 1, 1], "cpu")
    np.testing.assert_array_equal(c, brute_counts(x, s * 1.0001))
    assert c.max() == 6


def test_empty_cells_and_very_unequal_density():
    rng = np.random.default_rng(2)
    dense = rng.normal(0.0, 0.01, size=(800, 3))
    sparse = rng.uniform(-1.0, 1.0, size=(50, 3))
    x = np.concatenate([dense, sparse]).astype(np.float32)
    c, _ = grid_counts(x, 0.05, [-1, -1, -1], [1, 1, 1], "cpu")
    np.testing.assert_array_equal(c, brute_counts(x, 0.05))


def test_points_outside_the_gridded_box():
    rng = np.random.default_rng(3)
    x = rng.uniform(-3.0, 3.0, size=(600, 3)).astype(np.float32)
    c, _ = grid_counts(x, 0.4, [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], "cpu")
    np.testing.assert_array_equal(c, brute_counts(x, 0.4))


@pytest.mark.parametrize("n", [0, 1])
def test_zero_and_one_particle(n):
    x = np.zeros((n, 3), np.float32)
    c, _ = grid_counts(x, 0.1, [0, 0, 0], [1, 1, 1], "cpu")
    assert len(c) == n and (c == 0).all()


def test_two_particles_at_the_same_position():
    x = np.array([[0.3, 0.3, 0.3], [0.3, 0.3, 0.3], [0.9, 0.9, 0.9]], np.float32)
    c, _ = grid_counts(x, 0.1, [0, 0, 0], [1, 1, 1], "cpu")
    assert list(c) == [1, 1, 0]


def test_retired_particles_are_invisible():
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, size=(500, 3)).astype(np.float32)
    active = (rng.uniform(size=500) > 0.3).astype(np.int32)
    c, _ = grid_counts(x, 0.12, [0, 0, 0], [1, 1, 1], "cpu", active=active)
    live = active != 0
    ref = brute_counts(x[live], 0.12)
    np.testing.assert_array_equal(c[live], ref)
    assert (c[~live] == 0).all()


def test_huge_domain_keeps_grid_memory_bounded():
    rng = np.random.default_rng(5)
    x = rng.uniform(-1e3, 1e3, size=(300, 3)).astype(np.float32)
    x[:100] = rng.normal(0, 0.01, size=(100, 3))
    c, g = grid_counts(x, 0.02, [-1e3] * 3, [1e3] * 3, "cpu", max_cells=1 << 16)
    assert g.cell_count <= 1 << 16
    np.testing.assert_array_equal(c, brute_counts(x, 0.02))


def test_rebuild_after_motion(device):
    rng = np.random.default_rng(6)
    x = rng.uniform(0, 1, size=(700, 3)).astype(np.float32)
    g = NeighborGrid([0, 0, 0], [1, 1, 1], 0.1, 700, device=device)
    xa = wp.array(x, dtype=wp.vec3, device=device)
    g.build(xa)
    x2 = (x + rng.normal(0, 0.05, size=x.shape)).astype(np.float32)
    xa.assign(x2)
    g.build(xa)
    np.testing.assert_array_equal(g.count_neighbors(xa, 0.1).numpy(), brute_counts(x2, 0.1))


def test_grid_walk_visits_rows_in_dz_dy_order_and_slots_in_sorted_order():
    """The grid query (kernels.neighbors.grid_query / grid_query_next) that every neighbour sweep uses visits
    the 27 cells around a point as 9 rows (dz, then dy, each from -1 to 1) of three x-adjacent cells, each
    row's particles in sorted-slot order: the neighbour list it builds is exactly that walk filtered by
    distance, so the sums of every sweep are formed in this order on every device."""
    from warp_sphdem.kernels import neighbors as nk

    rng = np.random.default_rng(7)
    n, r = 400, 0.2
    x = rng.uniform(-0.1, 1.1, size=(n, 3)).astype(np.float32)  # some outside the box: clamped cells
    g = NeighborGrid([0, 0, 0], [1, 1, 1], r, n, device="cpu", margin_cells=0)
    xa = wp.array(x, dtype=wp.vec3, device="cpu")
    g.build(xa)
    cap = 64
    nl = nk.NeighborList()
    nl.nbr = wp.zeros((cap, n), dtype=wp.int32, device="cpu")
    nl.count = wp.zeros(n, dtype=wp.int32, device="cpu")
    nl.row_of_slot = wp.array(np.arange(n, dtype=np.int32), device="cpu")
    overflow = wp.zeros(2, dtype=wp.int32, device="cpu")
    warn = 40
    wp.launch(nk.build_neighbor_list, dim=n, inputs=[g.view, xa, n, r, nl, warn, overflow], device="cpu")
    assert overflow.numpy()[0] == 0
    # the peak from the warning count up: the longest list, or 0 where none reached it
    longest = int(nl.count.numpy().max())
    assert overflow.numpy()[1] == (longest if longest >= warn else 0)
    ids, start, end = g.values.numpy()[:n], g.cell_start.numpy(), g.cell_end.numpy()
    dims = np.array(g.dims)
    lo = np.array([g.view.lo[0], g.view.lo[1], g.view.lo[2]], np.float32)
    nbr, count = nl.nbr.numpy(), nl.count.numpy()
    for slot in range(n):
        i = ids[slot]
        c = np.clip(np.floor((x[i] - lo) * np.float32(g.view.inv_cell)).astype(int), 0, dims - 1)
        walk = []
        for dz in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    cc = c + (dx, dy, dz)
                    if np.all(cc >= 0) and np.all(cc < dims):
                        cid = (cc[2] * dims[1] + cc[1]) * dims[0] + cc[0]
                        walk += [j for j in ids[start[cid]:end[cid]]]
        d = x[walk] - x[i]
        expect = [j for j, dd in zip(walk, (d * d).sum(1)) if dd < np.float32(r * r)]
        assert list(nbr[: count[slot], slot]) == expect
    assert count.min() >= 1 and count.max() > 5  # itself, and a real neighbourhood


def test_the_grid_walk_is_written_once():
    """Every kernel that walks the cells around a point goes through the grid query, so the visiting order
    (and with it every sum) is defined in one place: only kernels/neighbors.py maps a point to its cell,
    reads a row of cells or spells out a loop over the neighbouring cells."""
    import re
    from pathlib import Path

    kernels = Path(__file__).resolve().parents[1] / "kernels"
    cell_loop = re.compile(r"grid_row_range|grid_cell\(|\.cell_(start|end)\[|for d[xyz] in ")
    hand_written = [str(p.relative_to(kernels)) for p in sorted(kernels.rglob("*.py"))
                    if p.name != "neighbors.py" or p.parent != kernels
                    if cell_loop.search(p.read_text())]
    assert hand_written == []
