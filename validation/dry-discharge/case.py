"""Dry sand draining through the floor opening of the ground-collapse box (scene ``ground-collapse-dry``,
paper section 5.1 without water) against the paper's observation: the dry sand "flows out without stopping
like an hourglass" and the (downward) velocity distribution "spreads to the left and right with time"."""

from warp_sphdem.validate import Check, run_scene

NAME = "dry-discharge"
TITLE = "dry discharge through the floor opening (paper 5.1): flows like an hourglass"
RESOLUTIONS = ("ci", "coarse", "seed")
DEFAULT_CPU = "ci"
DEFAULT_GPU = "seed"
OBSERVATION = "paper 5.1: dry sand flows out without stopping like an hourglass, the motion spreading sideways"
METRICS = '["discharge", "outlet_motion"]'


def dry_run(resolution, device) -> dict:
    """The dry box with the outlet-motion metric (shared with wet-discharge)."""
    return run_scene("ground-collapse-dry", resolution, device, overrides=(f"scene.metrics={METRICS}",))


def run(resolution, device):
    s = dry_run(resolution, device)
    m = s["metrics"]
    from warp_sphdem.scene.loading import load_scene

    sc = load_scene("ground-collapse-dry", resolution=resolution, gpu=device != "cpu").scene
    half = 0.5 * sc.domain.outlet.size[0]
    flowing = m.get("discharged_mass_kg", 0.0) > 0.0 and m.get("discharge_stopped_s") is None
    return [Check("still flowing at the end (discharge never stopped)", flowing, OBSERVATION, None, "true",
                  kind="published observation",
                  note=f"{m.get('discharged_mass_kg', 0.0):.3f} of {m.get('initial_mass_kg', 0.0):.3f} kg out by "
                       f"{s.get('sim_time', 0.0):.2f} s, {m.get('mean_flow_rate_kg_s') or 0.0:.3f} kg/s"),
            Check("sinking_reach_max_m (sinking grains beyond the opening's edge)", m.get("sinking_reach_max_m"),
                  OBSERVATION, half, "min", unit="m", kind="published observation",
                  note=f"opening half-width {half:.3f} m")]
