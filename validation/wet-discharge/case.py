"""Wet sand in the ground-collapse box (scene ``ground-collapse-wet``, liquid-bridge cohesion at the scene's
kappa) against the dry box at equal resolution, and with Table 1's larger kappa = 15, against the paper's
observations (section 5.1): with cohesion the outflow decreases significantly and the motion concentrates
around the opening; with a larger cohesion the soil mass stands and the outflow stops."""

import importlib.util
from pathlib import Path

from warp_sphdem.validate import Check, run_scene

NAME = "wet-discharge"
TITLE = "wet vs dry discharge (paper 5.1): less outflow, localised, stops"
RESOLUTIONS = ("ci", "coarse", "seed")
DEFAULT_CPU = "ci"
DEFAULT_GPU = "seed"
OBSERVATION = "paper 5.1: with cohesion the outflow decreased significantly, concentrated around the opening"
RATIO = 0.5  # "decreased significantly": read here as less than half of the dry mass
METRICS = '["discharge", "outlet_motion", "cohesion"]'


def _dry(resolution, device):
    spec = importlib.util.spec_from_file_location("dry_discharge_case", Path(__file__).parents[1] / "dry-discharge" / "case.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.dry_run(resolution, device)["metrics"]


def run(resolution, device):
    dry = _dry(resolution, device)
    wet = run_scene("ground-collapse-wet", resolution, device)["metrics"]
    strong = run_scene("ground-collapse-wet", resolution, device,
                       overrides=("soil.kappa=15", f"scene.metrics={METRICS}"))["metrics"]
    ratio = wet["discharged_mass_kg"] / dry["discharged_mass_kg"] if dry.get("discharged_mass_kg") else None
    reach_w, reach_d = wet.get("sinking_reach_max_m"), dry.get("sinking_reach_max_m")
    return [Check("wet / dry discharged mass", ratio, OBSERVATION, RATIO, "max", kind="published observation",
                  note=f"wet {wet['discharged_mass_kg']:.4f} kg, dry {dry['discharged_mass_kg']:.4f} kg, kappa "
                       f"{wet.get('kappa', 0.0):.3g} at this grain size"),
            Check("wet sinking reach below the dry one (localised)", reach_w is not None and reach_d is not None
                  and reach_w < reach_d, OBSERVATION, None, "true", kind="published observation",
                  note=f"wet {reach_w} m, dry {reach_d} m"),
            Check("kappa 15 (Table 1): the outflow stops", strong.get("discharge_stopped_s") is not None,
                  "paper 5.1: with a larger cohesion the soil mass stands and the outflow stops", None, "true",
                  kind="published observation",
                  note=f"{strong['discharged_mass_kg']:.4f} kg out, stopped at {strong.get('discharge_stopped_s')} s")]
