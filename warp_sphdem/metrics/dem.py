"""Metric plugins of the soil scenes: ``restitution`` (bounce), ``angle_of_repose`` (repose-cylinder),
``discharge`` (ground-collapse-dry), ``cohesion`` (the wet scenes' capillary parameters and Bond number),
``outlet_motion`` (where the grains move around the opening) and ``column_shape`` (repose-cylinder-wet).
Each class's docstring defines its keys; each metric reads the frame's own fields.
"""

from __future__ import annotations

import math

import numpy as np

from warp_sphdem.metrics.registry import register

__all__ = ["Restitution", "AngleOfRepose", "Discharge", "Cohesion", "OutletMotion", "ColumnShape", "repose_angle"]


@register("restitution")
class Restitution:
    """``restitution_set`` (the wall restitution) and ``restitution_measured`` of the first floor impact of
    particle 0, from energy in flight: before the impact the speed at contact height (z = r) is sqrt(v_z0^2 +
    2 g (z_0 - r)); after it, from the first frame that is flying upward and out of contact, sqrt(v_z^2 + 2 g
    (z - r)). Flight is ballistic, so the frame spacing does not matter."""

    needs = ("position", "velocity", "radius")

    def __init__(self, sim):
        sc = sim.scene
        self.e_set = sc.domain.wall_restitution if sc.domain.wall_restitution >= 0 else sc.soil.restitution
        self.g = float(-sim.gravity[2])
        self.floor = float(sc.domain.lo[2])
        p = sim.soil
        self.v_in = 0.0
        self.v_out = None
        self.went_down = False
        if p.count == 0:  # an empty scene has nothing to measure
            return
        self.r = float(p.radius.numpy()[0])
        z0 = float(p.x.numpy()[0, 2]) - self.floor
        vz0 = float(p.v.numpy()[0, 2])
        self.v_in = math.sqrt(vz0 * vz0 + 2.0 * self.g * max(z0 - self.r, 0.0))
        self.v_out = None
        self.went_down = False

    def frame(self, sim, fields):
        f = fields["soil"]
        if self.v_out is not None or len(f["position"]) == 0:
            return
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
    """Angle of repose (degrees) of a heap of spheres; see :class:`AngleOfRepose` for the method."""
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
    """``angle_of_repose_deg`` of the final heap on the floor, by a least-squares line through the heap surface
    height versus radius: particles are binned by distance from the heap axis (the first cylinder's centre,
    else the centre of mass) in bins of one diameter; the surface of a bin is its highest particle top (z +
    r); the fit takes the bins from 1.5 d to the heap edge, the last bin whose surface stands at least 2 d
    above the floor (the outer run-out of single grains is not heap). Also ``angle_of_repose_cone_deg`` =
    atan(2 H / D) with H the apex height (highest top) and D the heap diameter at 2 d height, and
    ``heap_height_m``, ``heap_diameter_m``."""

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
    """``discharge`` [[time_s, kg], ...] per frame (mass of retired particles, i.e. gone through the outlet or an
    open face), ``discharged_mass_kg`` (final), ``mass_flow_rate`` [[time_s, kg/s], ...] (centred differences
    between frames), ``mean_flow_rate_kg_s`` between 10 % and 90 % of the discharged mass,
    ``discharge_stopped_s`` (the first time after which less than 1 % more left), ``remaining_mass_kg``."""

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


@register("cohesion")
class Cohesion:
    """Echoes ``kappa`` (the factor the solver uses: ``soil.kappa_effective``), ``kappa_scene`` and
    ``kappa_reference_diameter_m`` (the scene's values), ``water_content``, ``contact_angle_rad``,
    ``surface_tension_n_m``, ``saturated_cohesion_factor``, and the granular Bond number ``bond_number`` =
    kappa 2 pi R gamma cos(theta) / (m g) of a median grain (the small-bridge limit of the bridge force at
    contact over the weight: the toroid's force is within a few % of it for the bridge volumes of a packing,
    and below it for the single large bridges of an isolated pair), ``bridges_mean`` (bridges per live grain,
    final frame)."""

    needs = ("radius",)

    def __init__(self, sim):
        self.sim = sim

    def frame(self, sim, fields):
        pass  # the bridge count is the run's final state's (result), which the last frame holds

    def result(self, sim):
        bridges = None
        dem = sim.solvers.get("soil")
        if dem is not None and "dem" in sim.model.parts:  # the DEM keeps bridge counts, the ballistic solver none
            nb = dem.nbridge[dem.cur].numpy()[: sim.soil.count]
            live = sim.soil.active.numpy()[: sim.soil.count] != 0
            bridges = float(nb[live].mean()) if live.any() else 0.0
        soil = sim.scene.soil
        on = bool(sim.scene.modules.cohesion)
        r = sim.soil.radius.numpy()[: sim.soil.count].astype(np.float64)
        rm = float(np.median(r)) if len(r) else 0.5 * soil.diameter
        g = float(np.linalg.norm([sim.gravity[0], sim.gravity[1], sim.gravity[2]]))
        m = soil.density * 4.0 / 3.0 * math.pi * rm ** 3
        f = soil.kappa_effective * 2.0 * math.pi * rm * soil.surface_tension * math.cos(soil.contact_angle) if on else 0.0
        return {"cohesion": on, "kappa": float(soil.kappa_effective) if on else 0.0,
                "kappa_scene": float(soil.kappa) if on else 0.0,
                "kappa_reference_diameter_m": float(soil.kappa_reference_diameter),
                "water_content": float(soil.water_content) if on else 0.0,
                "contact_angle_rad": float(soil.contact_angle), "surface_tension_n_m": float(soil.surface_tension),
                "saturated_cohesion_factor": float(soil.saturated_cohesion_factor),
                "bond_number": float(f / (m * g)) if g > 0 else None, "bridges_mean": bridges}


def outlet_distance(x: np.ndarray, outlet, floor: float) -> np.ndarray:
    """Distance (m) of points from the floor opening (a rectangle at z = floor)."""
    c, s = outlet.center, outlet.size
    dx = np.maximum(np.abs(x[:, 0] - c[0]) - 0.5 * s[0], 0.0)
    dy = np.maximum(np.abs(x[:, 1] - c[1]) - 0.5 * s[1], 0.0)
    dz = np.maximum(x[:, 2] - floor, 0.0)
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@register("outlet_motion")
class OutletMotion:
    """Where the grains move. A grain moves when its speed exceeds v_m = 0.1 sqrt(2 g d) (a tenth of the speed of
    a fall by one diameter); it is near the outlet when its centre lies within 2 W of the opening (distance to
    the floor rectangle, W its smaller width). Per frame ``moving_fraction_near_outlet`` [[time_s, fraction of
    moving grains near the outlet], ...] and ``moving_grains`` [[time_s, count], ...]; pooled over all frames
    after the first, ``moving_near_outlet_pooled`` (near / all moving) and ``moving_grains_mean`` (frames
    after the opening breaks). ``sinking_reach_m`` [[time_s, m], ...]: how far from the opening's centre line
    (x) the grains sinking faster than v_m reach (90th percentile of |x - x_outlet|; None with fewer than 10
    sinking grains), the spread of the paper's Fig. 7 downward-velocity field; ``sinking_reach_max_m`` its
    largest value after the opening breaks."""

    needs = ("position", "velocity", "radius")

    def __init__(self, sim):
        sc = sim.scene
        g = float(np.linalg.norm([sim.gravity[0], sim.gravity[1], sim.gravity[2]]))
        self.v_move = 0.1 * math.sqrt(2.0 * g * sc.soil.diameter)
        o = sc.domain.outlet
        self.width = min(o.size) if o.shape == "rect" else 0.0
        self.open_time = float(o.open_time)
        self.rows = []

    def frame(self, sim, fields):
        f = fields["soil"]
        live = f["active"] != 0
        x = f["position"][live].astype(np.float64)
        v = f["velocity"][live].astype(np.float64)
        moving = np.linalg.norm(v, axis=1) > self.v_move
        outlet = sim.scene.domain.outlet
        near = outlet_distance(x, outlet, float(sim.scene.domain.lo[2])) < 2.0 * self.width
        # the paper's Fig. 7 plots the downward velocity: its spread to the left and right (dry) or its
        # concentration around the opening (wet) is the horizontal reach of the grains sinking faster
        # than v_m, measured from the opening's centre line (90th percentile, m)
        sinking = v[:, 2] < -self.v_move
        reach = float(np.percentile(np.abs(x[sinking, 0] - outlet.center[0]), 90)) if sinking.sum() >= 10 else None
        self.rows.append((float(sim.time), int(moving.sum()), int((moving & near).sum()), reach))

    def result(self, sim):
        if self.width <= 0.0 or not self.rows:
            return {}
        # pooled over the frames after the opening breaks (before it, only the settling fill moves)
        rows = [r for r in self.rows[1:] if r[0] > self.open_time] or self.rows
        tot = sum(r[1] for r in rows)
        reach = [r[3] for r in rows if r[3] is not None]
        return {"moving_speed_threshold_m_s": self.v_move, "near_outlet_distance_m": 2.0 * self.width,
                "moving_fraction_near_outlet": [[t, (k / n) if n else None] for t, n, k, _ in self.rows],
                "moving_grains": [[t, n] for t, n, _, _ in self.rows],
                "sinking_reach_m": [[t, w] for t, _, _, w in self.rows],
                "sinking_reach_max_m": max(reach) if reach else None,
                "moving_near_outlet_pooled": (sum(r[2] for r in rows) / tot) if tot else None,
                "moving_grains_mean": float(np.mean([r[1] for r in rows]))}


@register("column_shape")
class ColumnShape:
    """The wet column of ``repose-cylinder-wet`` (stands, then deforms laterally): per frame ``column_height``
    [[time_s, m], ...] (the 99th-percentile grain top) and ``column_radius`` [[time_s, m], ...] (the 95th
    percentile of the distance from the cylinder axis plus r), ``height_at_lift_m`` (the frame at the first
    cylinder's ``lift_start``), ``column_stood_s`` (time after the wall has cleared the column top until the
    height first drops below 90 % of ``height_at_lift_m``; null if it never does), ``final_height_ratio`` and
    ``final_radius_ratio`` against the column at the lift."""

    needs = ("position", "radius")

    def __init__(self, sim):
        cyl = sim.scene.domain.cylinders
        self.axis = (cyl[0].center[0], cyl[0].center[1]) if cyl else None
        self.lift = cyl[0].lift_start if cyl else 0.0
        self.clear = None
        self.floor = float(sim.scene.domain.lo[2])
        self.rows = []

    def frame(self, sim, fields):
        f = fields["soil"]
        live = f["active"] != 0
        x = f["position"][live].astype(np.float64)
        r = f["radius"][live].astype(np.float64)
        if len(x) == 0:
            return
        axis = self.axis or (x[:, 0].mean(), x[:, 1].mean())
        top = x[:, 2] + r - self.floor
        rho = np.hypot(x[:, 0] - axis[0], x[:, 1] - axis[1]) + r
        self.rows.append((float(sim.time), float(np.percentile(top, 99)), float(np.percentile(rho, 95))))

    def result(self, sim):
        if not self.rows:
            return {}
        t = np.array([r[0] for r in self.rows])
        h = np.array([r[1] for r in self.rows])
        rad = np.array([r[2] for r in self.rows])
        k0 = int(np.searchsorted(t, self.lift - 1e-9))
        k0 = min(k0, len(t) - 1)
        h0, r0 = h[k0], rad[k0]
        out = {"column_height": [[float(a), float(b)] for a, b in zip(t, h)],
               "column_radius": [[float(a), float(b)] for a, b in zip(t, rad)],
               "height_at_lift_m": float(h0), "radius_at_lift_m": float(r0),
               "final_height_ratio": float(h[-1] / h0) if h0 > 0 else None,
               "final_radius_ratio": float(rad[-1] / r0) if r0 > 0 else None}
        cyl = sim.scene.domain.cylinders
        t_clear = None
        if cyl and cyl[0].lift_speed > 0:
            t_clear = cyl[0].lift_start + max(h0 - cyl[0].base, 0.0) / cyl[0].lift_speed
            out["wall_clears_column_s"] = float(t_clear)
        drop = np.nonzero((t > self.lift) & (h < 0.9 * h0))[0]
        out["column_drop_time_s"] = float(t[drop[0]]) if len(drop) else None
        out["column_stood_s"] = (max(float(t[drop[0]]) - t_clear, 0.0) if len(drop) else None) \
            if t_clear is not None else None
        return out
