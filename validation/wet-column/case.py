"""Wet lifted-cylinder test (scene ``repose-cylinder-wet``, paper section 4.2): the column of wet sand stands
after the cylinder is lifted, where the dry one (``repose-cylinder``) spreads into a heap; at ``seed`` (the
paper's 3 mm grains) the kappa calibration: at the scene's kappa = 7 the column stands until the cylinder has
cleared it and then deforms sideways, the behaviour by which the paper chose its kappa."""

from warp_sphdem.validate import Check, run_scene

NAME = "wet-column"
TITLE = "wet lifted-cylinder test: the column stands (and at seed: then spreads)"
RESOLUTIONS = ("ci", "coarse", "seed")
DEFAULT_CPU = "ci"
DEFAULT_GPU = "seed"
OBSERVATION = "paper 4.2: the wet column stood after the lift, then deformed rapidly sideways"
STANDS = 0.8  # final height over the height at the lift: the column keeps its shape
SPREADS = 0.5  # the dry heap keeps less than half of it
DEFORMS_RADIUS = 1.05  # seed: the column's radius grows by more than 5 % once it gives way
METRICS = '["angle_of_repose", "column_shape"]'


def run(resolution, device):
    wet = run_scene("repose-cylinder-wet", resolution, device)["metrics"]
    dry = run_scene("repose-cylinder", resolution, device, overrides=(f"scene.metrics={METRICS}",))["metrics"]
    checks = [Check("wet final_height_ratio", wet.get("final_height_ratio"), OBSERVATION, STANDS, "min",
                    kind="published observation", note=f"kappa {wet.get('kappa'):.3g} at this grain size"),
              Check("dry final_height_ratio", dry.get("final_height_ratio"), "dry sand spreads into a heap", SPREADS,
                    "max", kind="published observation")]
    if resolution == "seed":
        stood = wet.get("column_stood_s")
        checks.append(Check("wet column gives way after the cylinder clears it", stood is not None and stood > 0.0,
                            OBSERVATION, None, "true", kind="published observation",
                            note=f"column_stood_s = {stood}"))
        checks.append(Check("wet final_radius_ratio", wet.get("final_radius_ratio"), OBSERVATION, DEFORMS_RADIUS,
                            "min", kind="published observation"))
    return checks
