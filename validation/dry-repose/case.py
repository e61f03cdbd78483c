"""Angle of repose of dry sand after the lifted-cylinder test (scene ``repose-cylinder``, paper section 4.1)
against the experiment the paper reports: 26.5 degrees, mean of ten repeats of the pulling test."""

from warp_sphdem.validate import Check, run_scene

NAME = "dry-repose"
TITLE = "dry lifted-cylinder test: angle of repose vs the paper's experiment"
RESOLUTIONS = ("ci", "coarse", "seed")  # 8 mm, 4 mm, 3 mm grains
DEFAULT_CPU = "ci"
DEFAULT_GPU = "seed"
REFERENCE_DEG = 26.5
# the paper gives the mean of ten pulling tests and no spread; +- 3 deg is the usual scatter of repeated
# angle-of-repose measurements of one sand, set before any comparison
TOLERANCE_DEG = 3.0
METRICS = '["angle_of_repose", "column_shape"]'  # as wet-column's dry twin: one run serves both


def run(resolution, device):
    m = run_scene("repose-cylinder", resolution, device, overrides=(f"scene.metrics={METRICS}",))["metrics"]
    return [Check("angle_of_repose_deg (surface fit)", m.get("angle_of_repose_deg"), REFERENCE_DEG, TOLERANCE_DEG,
                  "abs", unit="deg", kind="published data",
                  note=f"atan(2H/D) = {m.get('angle_of_repose_cone_deg', float('nan')):.1f} deg; lift 0.1 m/s "
                       "(ci 0.2 m/s), assumed: the paper gives none")]
