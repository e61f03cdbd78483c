"""The floor opening closed until domain.outlet.open_time for water as for grains (the ground-collapse
scenes settle on a closed floor, then the 'sewer' breaks)."""

import numpy as np
import warp as wp

from warp_sphdem.scene.config import from_dict
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation

wp.config.quiet = True


def _scene(open_time):
    data = {
        "scene": {"name": "outlet"},
        "modules": {"sph": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [0.08, 0.04, 0.08], "walls": ["x-", "x+", "y-", "y+", "z-"],
                   "outlet": {"shape": "rect", "center": [0.04, 0.02], "size": [0.02, 0.04],
                              "open_time": open_time}},
        "water": {"spacing": 0.008, "ppe_tolerance": 1e-4},
        "time": {"end": 0.2, "output_interval": 0.01},
        "regions": [{"phase": "water", "shape": "box", "lo": [0.0, 0.0, 0.0], "hi": [0.08, 0.04, 0.04]}],
    }
    return from_dict(Scene, data, src="test")


def _active(sim):
    return int(sim.water.active.numpy()[: sim.water.count].sum())


def test_water_waits_for_the_outlet_to_open():
    sim = Simulation(_scene(0.06), "cpu", log=lambda m: None)
    n0 = _active(sim)
    sim.run_until(0.05)
    zmin = sim.water.x.numpy()[: sim.water.count, 2].min()
    assert _active(sim) == n0 and zmin > -0.002  # the covered opening holds the water like the floor
    sim.run_until(0.16)
    assert _active(sim) < n0  # open: water leaves through it


def test_water_leaves_at_once_without_open_time():
    sim = Simulation(_scene(0.0), "cpu", log=lambda m: None)
    n0 = _active(sim)
    sim.run_until(0.05)
    assert _active(sim) < n0


def test_grain_pushed_under_the_floor_edge_is_retired():
    # a grain leaving at the edge of the opening, its centre just below the floor plane and moving away
    # from the opening (pushed sideways by the grains after it): it has no floor contact and must be retired
    # as discharged, not fall under the floor and trip the outside guard
    d = 0.003
    data = {
        "scene": {"name": "edge"},
        "modules": {"dem": True},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [0.06, 0.03, 0.06], "walls": ["x-", "x+", "y-", "y+", "z-"],
                   "outlet": {"shape": "rect", "center": [0.03, 0.015], "size": [0.01, 0.03]}},
        "soil": {"diameter": d},
        "time": {"end": 0.1, "output_interval": 0.01},
        "regions": [{"phase": "soil", "shape": "points", "points": [[0.035 + 0.6 * d, 0.015, -0.05 * d]],
                     "velocity": [0.2, 0.0, 0.0]}],
    }
    sim = Simulation(from_dict(Scene, data, src="test"), "cpu", log=lambda m: None)
    sim.run_until(0.06)  # guard checked: raises Diverged if the grain is found under the floor
    assert int(sim.soil.active.numpy()[0]) == 0
