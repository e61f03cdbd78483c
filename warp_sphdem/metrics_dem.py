"""Metric plugins of the dry-soil scenes (``bounce``, ``repose-cylinder``, ``ground-collapse-dry``).

- ``restitution``: ``restitution_set`` (the wall restitution) and ``restitution_measured`` of the first
  floor impact of particle 0, from energy in flight: before the impact the speed at contact height
  (z = r) is sqrt(v_z0^2 + 2 g (z_0 - r)); after it, from the first frame that is flying upward and out of
  contact, sqrt(v_z^2 + 2 g (z - r)). Flight is ballistic, so the frame spacing does not matter.
- ``angle_of_repose``: ``angle_of_repose_deg`` of the final heap on the floor, by a least-squares line
  through the heap surface height versus radius: particles are binned by distance from the heap axis (the
  first cylinder's centre, else the centre of mass) in bins of one diameter; the surface of a bin is its
  highest particle top (z + r); the fit takes the bins from 1.5 d to the heap edge, the last bin whose
  surface stands at least 2 d above the floor (the outer run-out of single grains is not heap). Also
  ``angle_of_repose_cone_deg`` = atan(2 H / D) with H the apex height (highest top) and D the heap
  diameter at 2 d height, and ``heap_height_m``, ``heap_diameter_m``.
- ``discharge``: ``discharge`` [[time_s, kg], ...] per frame (mass of retired particles, i.e. gone through
  the outlet or an open face), ``discharged_mass_kg`` (final), ``mass_flow_rate`` [[time_s, kg/s], ...]
  (centred differences between frames), ``mean_flow_rate_kg_s`` between 10 % and 90 % of the discharged
  mass, ``discharge_stopped_s`` (the first time after which less than 1 % more left), ``remaining_mass_kg``.
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import register

__all__ = ["Restitution", "AngleOfRepose", "Discharge", "repose_angle"]


@register("restitution")
class Restitution:
    needs = ("position", "velocity", "radius")

    def __init__(self, sim):
        sc = sim.scene
        self.e_set = sc.domain.wall_restitution if sc.domain.wall_restitution >= 0 else sc.soil.restitution
        self.g = float(-sim.gravity[2])
        self.floor = float(sc.domain.lo[2])
        p = sim.soil
        self.r = float(p.radius.numpy()[0])
        z0 = float(p.x.numpy()[0, 2]) - self.floor
        vz0 = float(p.v.numpy()[0, 2])
        self.v_in = math.sqrt(vz0 * vz0 + 2.0 * self.g * max(z0 - self.r, 0.0))
        self.v_out = None
        self.went_down = False

    def frame(self, sim, fields):
        if self.v_out is not None:
            return
        f = fields["soil"]
        z = float(f["position"][0, 2]) - self.floor
        vz = float(f["velocity"][0, 2])
        if vz < 0.0:
            self.went_down = True
        elif self.went_down and vz > 0.0 and z > self.r:
            self.v_out = math.sqrt(vz * vz + 2.0 * self.g * (z - self.r))

    def result(self, sim):
        out = {"restitution_set": float(self.e_set)}
        out["restitution_measured"] = float(self.v_out / self.v_in) if self.v_out is not None and self.v_in > 0 else None
        return out


def repose_angle(x: np.ndarray, r: np.ndarray, floor: float, axis_xy, d: float) -> dict:
    """Angle of repose (degrees) of a heap of spheres; see the module docstring for the method."""
    rho = np.hypot(x[:, 0] - axis_xy[0], x[:, 1] - axis_xy[1])
    top = x[:, 2] + r - floor
    nb = int(np.ceil(rho.max() / d)) + 1 if len(rho) else 1
    b = np.minimum((rho / d).astype(int), nb - 1)
    surf = np.full(nb, np.nan)
    for k in range(nb):
        sel = b == k
        if sel.any():
            surf[k] = top[sel].max()
    centres = (np.arange(nb) + 0.5) * d
    tall = np.nonzero(np.nan_to_num(surf, nan=0.0) >= 2.0 * d)[0]
    out = {"heap_height_m": float(top.max()) if len(top) else 0.0}
    if len(tall) == 0:
        out.update(angle_of_repose_deg=0.0, angle_of_repose_cone_deg=0.0, heap_diameter_m=0.0)
        return out
    edge = int(tall.max())
    sel = [k for k in range(edge + 1) if centres[k] >= 1.5 * d and not np.isnan(surf[k])]
    diam = 2.0 * (edge + 1) * d
    out["heap_diameter_m"] = float(diam)
    out["angle_of_repose_cone_deg"] = float(math.degrees(math.atan(2.0 * out["heap_height_m"] / diam)))
    if len(sel) >= 2:
        slope = np.polyfit(centres[sel], surf[sel], 1)[0]
        out["angle_of_repose_deg"] = float(math.degrees(math.atan(max(-slope, 0.0))))
    else:
        out["angle_of_repose_deg"] = out["angle_of_repose_cone_deg"]
    out["fit_bins"] = len(sel)
    return out


@register("angle_of_repose")
class AngleOfRepose:
    needs = ("position", "radius")

    def __init__(self, sim):
        self.last = None

    def frame(self, sim, fields):
        f = fields["soil"]
        self.last = (f["position"].copy(), f["radius"].copy(), f["active"].copy())

    def result(self, sim):
        if self.last is None:
            return {}
        x, r, a = self.last
        live = a != 0
        x, r = x[live].astype(np.float64), r[live].astype(np.float64)
        cyl = sim.scene.domain.cylinders
        axis = (cyl[0].center[0], cyl[0].center[1]) if cyl else (x[:, 0].mean(), x[:, 1].mean())
        d = 2.0 * float(np.median(r)) if len(r) else sim.scene.soil.diameter
        return repose_angle(x, r, float(sim.scene.domain.lo[2]), axis, d)


@register("discharge")
class Discharge:
    needs = ()

    def __init__(self, sim):
        p = sim.soil
        self.mass = p.mass.numpy()[: p.count].astype(np.float64)
        self.total = float(self.mass.sum())
        self.curve = []

    def frame(self, sim, fields):
        gone = fields["soil"]["active"] == 0
        self.curve.append([float(sim.time), float(self.mass[gone].sum())])

    def result(self, sim):
        c = np.asarray(self.curve, dtype=np.float64).reshape(-1, 2)
        out = {"discharge": [[float(t), float(m)] for t, m in c],
               "discharged_mass_kg": float(c[-1, 1]) if len(c) else 0.0,
               "initial_mass_kg": self.total}
        out["remaining_mass_kg"] = self.total - out["discharged_mass_kg"]
        if len(c) >= 3:
            rate = np.gradient(c[:, 1], c[:, 0])
            out["mass_flow_rate"] = [[float(t), float(q)] for t, q in zip(c[:, 0], rate)]
            mfin = c[-1, 1]
            if mfin > 0:
                t10 = float(np.interp(0.1 * mfin, c[:, 1], c[:, 0]))
                t90 = float(np.interp(0.9 * mfin, c[:, 1], c[:, 0]))
                out["mean_flow_rate_kg_s"] = float(0.8 * mfin / (t90 - t10)) if t90 > t10 else None
                stop = np.nonzero(c[:, 1] >= 0.99 * mfin)[0]
                out["discharge_stopped_s"] = float(c[stop[0], 0]) if c[-1, 0] - c[stop[0], 0] > 0.05 else None
        return out
