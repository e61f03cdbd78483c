"""Falling-head permeameter (scene ``permeameter``): the flux through a fixed packed bed of 3 mm grains at
two heads against Ergun's correlation at the driving gradient measured inside the bed."""

from warp_sphdem.validate import Check, run_scene

NAME = "permeameter"
TITLE = "permeameter: flux through a packed bed vs Ergun (1952)"
RESOLUTIONS = ("coarse", "seed")  # ci is a 0.1 s smoke run, too short for the two measuring instants
DEFAULT_CPU = "coarse"
DEFAULT_GPU = "seed"
REFERENCE = "Ergun (1952), Chem. Eng. Prog. 48:89-94, at the measured bed gradient"
# Ergun's correlation is itself uncertain by this much: the same packed-bed data are fitted with the viscous
# constant 150 (Ergun 1952) or 180 (Macdonald et al. 1979), 20 % apart
TOLERANCE = 0.15


def run(resolution, device):
    m = run_scene("permeameter", resolution, device)["metrics"]
    checks = []
    for (t, q), (_, qe), (_, h), (_, share) in zip(m["flux"], m["flux_ergun"], m["head_m"], m["inertial_fraction"]):
        checks.append(Check(f"flux at t = {t:.2f} s (head {1e3 * h:.1f} mm)", q, qe, TOLERANCE, "rel", unit="m/s",
                            kind="correlation", note=f"{REFERENCE}; inertial share {share:.2f}"))
    return checks
