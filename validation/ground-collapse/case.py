"""Ground collapse with groundwater (scene ``ground-collapse``, paper section 5.2): soil and water drain
through the floor opening, a hollow grows horizontally near the water table under a roof and, at the
paper's grain size (``seed``), the roof falls in."""

from warp_sphdem.validate import Check, run_scene

NAME = "ground-collapse"
TITLE = "ground collapse over a floor opening (paper 5.2): hollow at the water table, roof collapse"
RESOLUTIONS = ("coarse", "seed")  # ci is a 0.1 s smoke run, shorter than the hollow takes to form
DEFAULT_CPU = "coarse"
DEFAULT_GPU = "seed"
OBSERVATION = ("paper 5.2: a hollow grows horizontally near the water table, its ceiling destabilises and "
               "collapses, and the arched ceiling re-forms")


def run(resolution, device):
    from warp_sphdem.scene.loading import load_scene

    sc = load_scene("ground-collapse", resolution=resolution, gpu=device != "cpu").scene
    m = run_scene("ground-collapse", resolution, device)["metrics"]
    width = float(sc.domain.outlet.size[0])
    cell = 2.0 * float(sc.soil.diameter)  # the cavity metric's cell
    table0 = m["water_table_m"][0][1]
    roofs = [r for _, r in m["cavity_roof_m"] if r > 0.0]
    roof = max(roofs) if roofs else None
    checks = [Check("soil and water leave through the opening",
                    m["discharged_soil_final_kg"] > 0.0 and m["discharged_water_final_kg"] > 0.0, OBSERVATION,
                    None, "true", kind="published observation",
                    note=f"soil {m['discharged_soil_final_kg']:.3f} kg, water {m['discharged_water_final_kg']:.3f} kg"),
              Check("cavity_width_max_m (a roofed hollow wider than the opening)", m["cavity_width_max_m"],
                    OBSERVATION, width, "min", unit="m", kind="published observation",
                    note=f"opening {width:.3f} m"),
              Check("highest cavity roof against the initial water table", roof, table0, 2.0 * cell, "abs",
                    unit="m", kind="published observation", note="within two cells of the cavity metric")]
    if resolution == "seed":
        checks.append(Check("roof_collapse_count", m["roof_collapse_count"], OBSERVATION, 1, "min",
                            kind="published observation"))
    return checks
