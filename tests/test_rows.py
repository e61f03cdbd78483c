"""The rows a particle carries between ranks (``warp_sphdem.parallel.rows``): the device path (Warp indexed
gathers and scatters staged through host buffers, taken on a GPU) reads and writes exactly what the host
path (numpy views, taken on the CPU) does, for every kind of row: slot fields, the wall springs (strided)
and the Verlet-list entries with their history (at each rank's list position)."""

from __future__ import annotations

import numpy as np
import pytest

from warp_sphdem import Simulation, load_scene
from warp_sphdem.parallel.rows import PhaseRows


@pytest.fixture(scope="module")
def sim():
    s = Simulation(load_scene("repose-cylinder-wet", resolution="ci").scene, "cpu", log=lambda m: None)
    s.advance(300)  # contacts, bridges and wall springs with history
    return s


def _snapshot(rows: PhaseRows) -> dict:
    return {n: rows.get(np.arange(rows.n), [n])[n] for n in rows.names()}


def test_device_path_reads_what_the_host_path_reads(sim):
    dem = sim.solvers["soil"]
    assert dem.params.cohesion
    host, dev = PhaseRows(sim.soil, dem), PhaseRows(sim.soil, dem, on_device=True)
    assert not host.on_device and dev.on_device
    ids = np.random.default_rng(1).permutation(host.n)[: host.n // 2]
    a, b = host.get(ids), dev.get(ids)
    assert sorted(a) == sorted(b) == sorted(host.names())
    assert {"entry", "xi_h", "bvol", "bforce", "wall_xi"} <= set(a)
    assert np.count_nonzero(a["count"]) > 0 and np.count_nonzero(a["xi_h"]) > 0 and np.count_nonzero(a["bvol"]) > 0
    for n in a:
        assert a[n].shape == b[n].shape and a[n].dtype == b[n].dtype, n
        assert np.array_equal(a[n], b[n]), n
    assert np.array_equal(host.column("x", ids), dev.column("x", ids))
    assert np.array_equal(host.column("x", ids, 2), dev.column("x", ids, 2))
    assert dev.column("x", ids[:0]).shape == (0, 3) and dev.column("x", ids[:0], 0).shape == (0,)


def test_device_path_writes_what_the_host_path_writes(sim):
    dem = sim.solvers["soil"]
    host, dev = PhaseRows(sim.soil, dem), PhaseRows(sim.soil, dem, on_device=True)
    before = _snapshot(host)
    ids = np.arange(0, host.n, 3)
    src = host.get(ids[::-1])  # the rows of other particles, written over these
    for rows in (host, dev):
        rows.put(ids, src)
        rows.set("x_build", ids[:5], 1.0e15)
        rows.set("active", ids[5:9], 0)
        if rows is host:
            want = _snapshot(host)
            for n, v in before.items():  # back to the start for the device path
                host.put(np.arange(host.n), {n: v})
            assert all(np.array_equal(_snapshot(host)[n], before[n]) for n in before)
    got = _snapshot(host)
    for n in want:
        assert np.array_equal(got[n], want[n]), n
    assert not np.array_equal(want["x"], before["x"])
    for n, v in before.items():
        host.put(np.arange(host.n), {n: v})
