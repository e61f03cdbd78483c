"""A block and a sphere on an inclined floor (gravity tilted): Coulomb sliding friction and rolling without
slip of the DEM tangential contact (paper section 3.4) against the textbook accelerations."""

import math

from warp_sphdem.validate import Check

NAME = "slope"
TITLE = "block and sphere on a slope: stick, slide, roll"
RESOLUTIONS = ("ci",)
DEFAULT_CPU = "ci"
DEFAULT_GPU = "ci"
MU, D, K, RHO, G = 0.57, 0.003, 1000.0, 2600.0, 9.81
R = 0.5 * D
M = RHO * math.pi / 6.0 * D ** 3
# the acceleration is the mean over 20 ms after the tangential spring has taken up the load: 1 %
ACC_TOLERANCE = 0.01
STICK_TOLERANCE = 1e-3  # m/s2: a stuck block creeps only by its elastic tangential spring


def _slope(theta_deg, block, device, t_end=0.03, t_a=0.01):
    """Displacement along the slope at t_end and the mean acceleration between t_a and t_end."""
    import numpy as np

    from warp_sphdem.scene.config import from_dict
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation

    th = math.radians(theta_deg)
    data = {"scene": {"name": "slope"}, "modules": {"gravity": True, "dem": True},
            "domain": {"lo": [-0.05, -0.05, 0.0], "hi": [0.05, 0.05, 0.05],
                       "gravity": [G * math.sin(th), 0.0, -G * math.cos(th)], "walls": ["z-"]},
            "soil": {"diameter": D, "stiffness": K, "friction": MU, "density": RHO},
            "time": {"end": 1.0, "output_interval": 1.0},
            "regions": [{"phase": "soil", "shape": "points", "points": [[0.0, 0.0, R - M * G * math.cos(th) / K]]}]}
    sim = Simulation(from_dict(Scene, data, src=NAME), device, log=lambda m: None)
    if block:
        sim.solvers["soil"].rotation = False
    n_a, n = int(round(t_a / sim.dt)), int(round(t_end / sim.dt))
    v_a = 0.0
    for k in range(n):
        sim.step()
        if k + 1 == n_a:
            v_a = float(sim.soil.v.numpy()[0, 0])
    acc = (float(sim.soil.v.numpy()[0, 0]) - v_a) / ((n - n_a) * sim.dt)
    return float(np.asarray(sim.soil.x.numpy())[0, 0]), acc


def run(resolution, device):
    crit = math.degrees(math.atan(MU))
    slide = lambda deg: G * (math.sin(math.radians(deg)) - MU * math.cos(math.radians(deg)))
    _, a_stick = _slope(crit - 3.0, True, device)
    _, a_slide = _slope(crit + 3.0, True, device)
    _, a_roll = _slope(30.0, False, device)
    _, a_slip = _slope(70.0, False, device)
    return [Check("block at atan(mu) - 3 deg: acceleration", a_stick, 0.0, STICK_TOLERANCE, "abs", unit="m/s2",
                  note="sticks"),
            Check("block at atan(mu) + 3 deg: acceleration", a_slide, slide(crit + 3.0), ACC_TOLERANCE, "rel",
                  unit="m/s2", note="g (sin - mu cos)"),
            Check("sphere at 30 deg: acceleration", a_roll, 5.0 / 7.0 * G * math.sin(math.radians(30.0)),
                  ACC_TOLERANCE, "rel", unit="m/s2", note="rolls without slip: 5/7 g sin (tan <= 7 mu / 2)"),
            Check("sphere at 70 deg: acceleration", a_slip, slide(70.0), ACC_TOLERANCE, "rel", unit="m/s2",
                  note="slips: g (sin - mu cos)")]
