"""One 3 mm sand grain settling in still water (scene ``settling-sphere``): its terminal velocity against
the drag law of the solver (paper eq. 7-10, 21) solved analytically at the porosity the grain sees, and
against Schiller & Naumann's single-sphere drag in unbounded water."""

from warp_sphdem.validate import Check, run_scene

NAME = "settling-grain"
TITLE = "settling grain: terminal velocity vs the drag law"
RESOLUTIONS = ("ci", "coarse", "seed")
DEFAULT_CPU = "ci"
DEFAULT_GPU = "seed"
# the terminal window averages 10+ frames of a grain that is within 0.5 % of terminal; the SPH water around
# it is not quite still (its particles are larger than the grain): 5 %
LAW_TOLERANCE = 0.05
# the unbounded-fluid value differs by the porosity the grain sees (eps < 1 hinders the fall): 10 %
SN_TOLERANCE = 0.10


def run(resolution, device):
    m = run_scene("settling-sphere", resolution, device)["metrics"]
    return [Check("terminal_velocity (drag law at the porosity seen)", m.get("terminal_velocity"),
                  m.get("terminal_velocity_reference"), LAW_TOLERANCE, "rel", unit="m/s", kind="analytic",
                  note=f"porosity seen {m.get('porosity_seen', float('nan')):.4f}"),
            Check("terminal_velocity (Schiller-Naumann, unbounded)", m.get("terminal_velocity"),
                  m.get("schiller_naumann_velocity"), SN_TOLERANCE, "rel", unit="m/s", kind="correlation",
                  note="Schiller & Naumann (1933), Z. Ver. Dtsch. Ing. 77:318-320")]
