"""The supply cycles of a ground-collapse run, from its summary.json and scene.toml: for each on-window of
``water.supply`` (the groundwater raised, the outlet shut with ``close_outlet``) and the drain that follows
it, the soil that left in each, the water table at the window's end, and the cavity's roof and the
surface settlement at the drain's end. Shows whether each cycle takes more soil and whether the cavity
climbs to the surface.

``python tools/cycles.py RUN_DIR [RUN_DIR ...] [--json OUT]``

Series are read at the last frame at or before each time (``metrics.ground_collapse``, at the run's
``time.output_interval``). ``--json`` writes ``{run: {"supply": ..., "cycles": [...], "roof_collapses":
..., ...}}``.
"""

from __future__ import annotations

import argparse
import json
import sys
try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

import numpy as np


def _at(series, t: float):
    """The value at the last frame at or before t (s): a window's edges fall between frames, and a value
    interpolated there would mix the drain into the on-window."""
    a = np.array([(s, v if v is not None else np.nan) for s, v in series], float)
    k = int(np.searchsorted(a[:, 0], t + 1e-9, side="right")) - 1
    return float(a[max(k, 0), 1])


def cycles(run_dir: str) -> dict:
    s = json.load(open(f"{run_dir}/summary.json"))
    m = s["metrics"]
    with open(f"{run_dir}/scene.toml", "rb") as f:
        su = tomllib.load(f).get("water", {}).get("supply", {})
    t_end = float(s["sim_time"])
    start, period, duration = su.get("start", 0.0), su.get("period", 0.0), su.get("duration", 0.0)
    rows = []
    if period > 0.0:
        k = 0
        while start + k * period < t_end - 1e-9:
            on0 = start + k * period
            d0, d1 = min(on0 + duration, t_end), min(on0 + period, t_end)
            soil = m["discharged_soil_kg"]
            rows.append({
                "on_s": [round(on0, 4), round(d0, 4)], "drain_s": [round(d0, 4), round(d1, 4)],
                "soil_out_while_on_kg": round(_at(soil, d0) - _at(soil, on0), 5),
                "soil_out_draining_kg": round(_at(soil, d1) - _at(soil, d0), 5),
                "water_table_at_on_end_m": round(_at(m["water_table_m"], d0), 4),
                "roof_at_drain_end_m": round(_at(m["cavity_roof_m"], d1), 4),
                "surface_settlement_at_drain_end_m": round(_at(m["surface_settlement_m"], d1), 4),
            })
            k += 1
    return {"status": s["status"], "sim_time_s": t_end, "wall_time_s": s["wall_time"], "particles": s["particles"],
            "kappa": m.get("kappa"), "supply": su, "cycles": rows, "roof_collapses": m.get("roof_collapses"),
            "roof_collapse_count": m.get("roof_collapse_count"),
            "discharged_soil_final_kg": m.get("discharged_soil_final_kg"),
            "surface_settlement_final_m": m.get("surface_settlement_final_m")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folders of ground-collapse with water.supply")
    ap.add_argument("--json", metavar="OUT", help="also write the cycles of every run to this JSON file")
    a = ap.parse_args(argv)
    out = {}
    for r in a.runs:
        c = out[r] = cycles(r)
        print(f"{r}: {c['status']}, {c['sim_time_s']:g} s, kappa {c['kappa']}, roof collapses "
              f"{c['roof_collapse_count']}, soil out {c['discharged_soil_final_kg']:.3f} kg, surface "
              f"{1e3 * (c['surface_settlement_final_m'] or 0.0):.1f} mm")
        for row in c["cycles"]:
            print(f"  on {row['on_s'][0]:.2f}-{row['on_s'][1]:.2f} s: table {1e3 * row['water_table_at_on_end_m']:.0f} mm,"
                  f" soil {row['soil_out_while_on_kg']:.3f} kg; drain to {row['drain_s'][1]:.2f} s: soil "
                  f"{row['soil_out_draining_kg']:.3f} kg, roof {1e3 * row['roof_at_drain_end_m']:.0f} mm, surface "
                  f"{1e3 * row['surface_settlement_at_drain_end_m']:.1f} mm")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
