"""Hydrostatic tank: water at rest (scene ``hydrostatic``) against the exact pressure rho g (H - z)."""

from warp_sphdem.validate import Check, run_scene

NAME = "hydrostatic"
TITLE = "water at rest: pressure rho g (H - z), no currents"
RESOLUTIONS = ("ci",)
DEFAULT_CPU = "ci"
DEFAULT_GPU = "ci"
REFERENCE = "analytic: P = rho g (H - z)"
# the free-surface particles carry P = 0 half a spacing below the true surface: 1/80 of rho g H for the 40
# layers of ci, so 2 % bounds the bottom pressure; 1 % of sqrt(g H) bounds the currents of water at rest
PRESSURE_TOLERANCE = 0.02
SPURIOUS_TOLERANCE = 0.01


def run(resolution, device):
    m = run_scene("hydrostatic", resolution, device)["metrics"]
    return [Check("bottom_pressure_pa", m["bottom_pressure_pa"], m["bottom_pressure_exact_pa"], PRESSURE_TOLERANCE,
                  "rel", unit="Pa"),
            Check("pressure_slope_rel_error", m["pressure_slope_rel_error"], "-rho g", PRESSURE_TOLERANCE, "max"),
            Check("spurious_velocity_rel", m["spurious_velocity_rel"], "0 (|v| / sqrt(g H))", SPURIOUS_TOLERANCE,
                  "max")]
