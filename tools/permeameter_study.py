"""Permeameter study: flux through the fixed packed bed of scenes/permeameter.toml against Ergun (1952).

Runs the scene (any preset, ``--set`` overrides) and prints, at each of the two measuring instants, the
head above the bed, the measured flux q = -dh/dt, Ergun's flux for the bed's porosity and grain size at
the driving gradient rho g (h + L) / L, the share of Ergun's inertial term, and the relative error. Also
fits the pressure of the water inside the bed (least squares P(z), interior of the bed) at each instant
and gives Ergun's flux at that measured gradient, which isolates the drag closure from entry/exit effects.

    python tools/permeameter_study.py [--scene permeameter] [--resolution coarse] [--set KEY=VALUE ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="permeameter", help="built-in scene name or a .toml path")
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default=None)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)

    from warp_sphdem.metrics_coupled import ergun_flux
    from warp_sphdem.output import read_frames
    from warp_sphdem.runner import RunOptions, run

    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="permeameter-")) / "run"
    res = run(RunOptions(scene=a.scene, resolution=a.resolution, device=a.device, out=str(out), quiet=True,
                         overrides=list(a.overrides)))
    s = res.summary
    m = s["metrics"]
    print(f"status {s['status']}, {s['steps']} steps, dt = {s['dt']:.3g} s, wall {s['wall_time']:.1f} s, "
          f"particles {s['particles']}")
    print(f"bed: porosity {m['porosity_bed']:.4f} (water particles in it see {m['porosity_bed_measured']:.4f}), "
          f"d = {m['grain_diameter_m'] * 1e3:.2f} mm, L = {m['bed_length_m'] * 1e3:.1f} mm")
    print(f"{'t [s]':>7} {'head [mm]':>10} {'q [mm/s]':>10} {'Ergun [mm/s]':>13} {'inertial':>9} {'error':>8}")
    for (t, q), (_, u), (_, h), (_, f) in zip(m["flux"], m["flux_ergun"], m["head_m"], m["inertial_fraction"]):
        print(f"{t:7.3f} {h * 1e3:10.2f} {q * 1e3:10.3f} {u * 1e3:13.3f} {f:9.2f} {q / u - 1:+8.3f}")

    # pressure gradient inside the bed from the stored frames
    sc = json.loads(json.dumps(m))
    L = sc["bed_length_m"]
    eps, d = sc["porosity_bed"], sc["grain_diameter_m"]
    from warp_sphdem.scenes import load_scene

    scene = load_scene(str(out / "scene.toml"), resolution="auto").scene
    rho, nu = scene.water.density, scene.water.kinematic_viscosity
    g = 9.81
    h_k = 2.4 * scene.water.spacing
    times = [t for t, _ in m["flux"]]
    for ft, _, fields in read_frames(out / "frames.h5"):
        if not any(abs(ft - t) < 1e-9 for t in times):
            continue
        w = fields["water"]
        x, p, live = w["position"], w["pressure"], w["active"] != 0
        sel = live & (x[:, 2] > h_k) & (x[:, 2] < L - 0.5 * h_k)
        if sel.sum() < 5:
            continue
        slope = np.polyfit(x[sel, 2], p[sel], 1)[0]
        grad = max(slope + rho * g, 0.0)  # downward flow: P rises upward in the bed
        u = ergun_flux(grad, eps, d, rho, nu, scene.coupling.ergun_alpha, scene.coupling.ergun_beta)
        q = dict((round(t, 9), v) for t, v in m["flux"])[round(ft, 9)]
        print(f"t = {ft:.3f} s: bed-interior gradient -dP/dz + rho g = {grad:.0f} Pa/m "
              f"(head-based {rho * g * (dict((round(t, 9), v) for t, v in m['head_m'])[round(ft, 9)] + L) / L:.0f}); "
              f"Ergun flux there {u * 1e3:.3f} mm/s, measured {q * 1e3:.3f} mm/s ({q / u - 1:+.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
