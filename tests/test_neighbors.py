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
