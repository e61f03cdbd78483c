"""Restitution and contact time of the DEM normal contact (the paper's linear spring and dashpot, eq. 24-26):
the ``bounce`` scene (a 3 mm grain dropped on the floor) against the restitution the scene sets, and a
head-on wall and pair impact against the contact time of the damped linear oscillator."""

import math

import numpy as np

from warp_sphdem.validate import Check, run_scene

NAME = "restitution"
TITLE = "restitution coefficient and contact time of the DEM contact"
RESOLUTIONS = ("ci", "coarse")
DEFAULT_CPU = "ci"
DEFAULT_GPU = "ci"
# the restitution error of a resolved contact is first order in dt, ~0.5 % at 100 steps per contact (the
# bounce scene); the contact duration is counted in whole steps of a 500-step contact (0.2 %), and the
# integrator's phase error adds ~1 %
RESTITUTION_TOLERANCE = 0.01
CONTACT_TIME_TOLERANCE = 0.02

D, K, RHO, E = 0.003, 1000.0, 2600.0, 0.5
R = 0.5 * D
M = RHO * math.pi / 6.0 * D ** 3


def contact_time(e, m_eff, k=K):
    """Duration of a linear spring-dashpot contact whose damping gives restitution e: the half period of
    m x'' + eta x' + k x = 0, t_c = sqrt(m_eff / k) sqrt(pi^2 + ln(e)^2)."""
    return math.sqrt(m_eff / k) * math.sqrt(math.pi ** 2 + math.log(e) ** 2)


def _sim(points, velocities, walls, device):
    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation

    data = {"scene": {"name": "restitution-impact"}, "modules": {"gravity": True, "dem": True},
            "domain": {"lo": [-0.05, -0.05, 0.0], "hi": [0.05, 0.05, 0.05], "gravity": [0.0, 0.0, 0.0],
                       "walls": list(walls)},
            "soil": {"diameter": D, "stiffness": K, "restitution": E, "density": RHO},
            "time": {"end": 1.0, "output_interval": 1.0, "dem_steps_per_contact": 500},
            "regions": [{"phase": "soil", "shape": "points", "points": points}]}
    sim = Simulation(from_dict(Scene, data, src=NAME), device, log=lambda m: None)
    sim.soil.v.assign(np.asarray(velocities, dtype=np.float32))
    return sim


def _impact(device, pair):
    """(restitution, contact time s) of a wall impact at 0.5 m/s or a head-on pair at 2 x 0.25 m/s."""
    gap = 2e-5
    if pair:
        sim = _sim([[-R - gap, 0.0, 0.02], [R + gap, 0.0, 0.02]], [[0.25, 0, 0], [-0.25, 0, 0]], (), device)
    else:
        sim = _sim([[0.0, 0.0, R + gap]], [[0.0, 0.0, -0.5]], ("z-",), device)
    t_in = t_out = None
    for k in range(4000):
        sim.step()
        x = sim.soil.x.numpy()
        overlap = 2 * R - (x[1, 0] - x[0, 0]) if pair else R - x[0, 2]
        if overlap > 0 and t_in is None:
            t_in = k
        if t_in is not None and overlap <= 0:
            t_out = k
            break
    if t_out is None:
        return None, None
    v = sim.soil.v.numpy()
    e = (v[1, 0] - v[0, 0]) / 0.5 if pair else v[0, 2] / 0.5
    return float(e), (t_out - t_in) * sim.dt


def run(resolution, device):
    m = run_scene("bounce", resolution, device)["metrics"]
    checks = [Check("restitution_measured (bounce scene, floor)", m["restitution_measured"], m["restitution_set"],
                    RESTITUTION_TOLERANCE, "rel", kind="analytic", note="energy in flight before and after")]
    for pair, m_eff, what in ((False, M, "wall"), (True, 0.5 * M, "pair")):
        e, tc = _impact(device, pair)
        checks.append(Check(f"restitution ({what} impact, 500 steps per contact)", e, E, RESTITUTION_TOLERANCE,
                            "rel", kind="analytic"))
        checks.append(Check(f"contact_time_s ({what} impact)", tc, contact_time(E, m_eff), CONTACT_TIME_TOLERANCE,
                            "rel", unit="s", kind="analytic", note="damped linear oscillator"))
    return checks
