"""Metric plugins of the water scenes: ``hydrostatic`` and ``dam_break`` (see :mod:`warp_sphdem.metrics.registry`).

Shared keys: ``cg_iterations_mean`` (ISPH solver statistics), ``volume_drift_rel`` = max over frames of
|V(t)/V(0) - 1| with V = sum_i m_i / rho_i over interior particles plus m_i / rho_f over free-surface
ones (their kernel sum is cut by the surface, so their SPH density does not measure compression), and
``density_interior_dev_max`` = max over frames of |mean interior rho / rho_f - 1|.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from warp_sphdem.metrics.registry import register

__all__ = ["Hydrostatic", "DamBreak", "load_martin_moyce", "MARTIN_MOYCE_A"]

MARTIN_MOYCE_A = 0.05715  # m, column width a of Martin & Moyce (1952)


def load_martin_moyce(path=None) -> dict:
    """The reference table: {"front": (T, Z) arrays, "height": (tau, H) arrays}. By default the copy that
    ships with the package (``warp_sphdem/metrics/data/martin_moyce_1952_dam_break.txt``, its source in
    the file's header)."""
    if path is None:
        from importlib import resources

        path = resources.files("warp_sphdem.metrics").joinpath("data", "martin_moyce_1952_dam_break.txt")
    text = Path(path).read_text() if isinstance(path, (str, Path)) else path.read_text()
    blocks, cur = {}, None
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("# [front]"):
            cur = blocks.setdefault("front", [])
        elif s.startswith("# [height]"):
            cur = blocks.setdefault("height", [])
        elif s and not s.startswith("#") and cur is not None:
            cur.append([float(v) for v in s.split()[:2]])
    return {k: np.asarray(v, dtype=np.float64) for k, v in blocks.items()}


class _WaterMetric:
    needs = ("position", "velocity", "pressure", "density", "free_surface")

    def __init__(self, sim):
        self.solver = sim.solvers["water"]
        p = sim.water
        self.mass = p.mass.numpy()[: p.count].astype(np.float64)
        self.rho_f = float(sim.scene.water.density)
        self.d = float(sim.scene.water.spacing)
        self.v0 = None
        self.vol_drift = 0.0
        self.dens_dev = 0.0

    def _volume(self, f):
        live = f["active"] != 0
        fs = f["free_surface"] != 0
        rho = f["density"].astype(np.float64)
        inner = live & ~fs
        v = float(np.sum(self.mass[inner] / rho[inner]) + np.sum(self.mass[live & fs]) / self.rho_f)
        if inner.any():
            self.dens_dev = max(self.dens_dev, abs(float(rho[inner].mean()) / self.rho_f - 1.0))
        return v

    def _track_volume(self, f, count_retired=False):
        v = self._volume(f)
        if self.v0 is None:
            self.v0 = v
        elif v > 0:
            self.vol_drift = max(self.vol_drift, abs(v / self.v0 - 1.0))
        return v / self.v0 if self.v0 else 1.0

    def _common(self):
        st = self.solver.stats()
        return {"cg_iterations_mean": st["cg_iterations_mean"], "cg_iterations_max": st["cg_iterations_max"],
                "cg_unconverged_steps": st["cg_unconverged_steps"], "cg_residual_rel_max": st["cg_residual_rel_max"],
                "volume_drift_rel": self.vol_drift, "density_interior_dev_max": self.dens_dev}


@register("hydrostatic")
class Hydrostatic(_WaterMetric):
    """Tank at rest, evaluated on the last frame. H is the water height of the initial fill (volume over
    footprint); exact pressure rho g (H - z).

    ``bottom_pressure_rel_error``: mean pressure of the bottom layer (z < lo + d) against rho g (H - z_mean);
    ``pressure_slope_rel_error`` and ``pressure_profile_r2``: least-squares line P(z) over interior
    particles against slope -rho g; ``spurious_velocity_rel``: max |v| / sqrt(g H);
    ``free_surface_flatness_rel``: std of the highest particle per column of width d, over d."""

    def __init__(self, sim):
        super().__init__(sim)
        p = sim.water
        x = p.x.numpy()[: p.count].astype(np.float64)
        dom = sim.scene.domain
        self.z0 = float(dom.lo[2])
        foot = (x[:, 0].max() - x[:, 0].min() + self.d) * (x[:, 1].max() - x[:, 1].min() + self.d)
        self.H = p.count * self.d ** 3 / foot
        self.g = float(np.linalg.norm(sim.scene.domain.gravity))
        self.last = None

    def frame(self, sim, fields):
        f = fields["water"]
        self._track_volume(f)
        self.last = f

    def result(self, sim):
        f = self.last
        live = f["active"] != 0
        x = f["position"][live].astype(np.float64)
        v = f["velocity"][live].astype(np.float64)
        P = f["pressure"][live].astype(np.float64)
        fs = f["free_surface"][live] != 0
        z = x[:, 2] - self.z0
        bot = z < self.d
        exact_bot = self.rho_f * self.g * (self.H - z[bot].mean())
        inner = ~fs
        A = np.stack([z[inner], np.ones(inner.sum())], axis=1)
        coef, *_ = np.linalg.lstsq(A, P[inner], rcond=None)
        pred = A @ coef
        ss = float(np.sum((P[inner] - P[inner].mean()) ** 2))
        r2 = 1.0 - float(np.sum((P[inner] - pred) ** 2)) / ss if ss > 0 else 0.0
        cols = {}
        for (cx, cy), zz in zip(np.floor(x[:, :2] / self.d).astype(int).tolist(), z):
            cols[(cx, cy)] = max(cols.get((cx, cy), -1e30), zz)
        tops = np.asarray(list(cols.values()))
        out = {
            "bottom_pressure_rel_error": abs(float(P[bot].mean()) / exact_bot - 1.0),
            "bottom_pressure_pa": float(P[bot].mean()),
            "bottom_pressure_exact_pa": exact_bot,
            "pressure_slope_rel_error": abs(-coef[0] / (self.rho_f * self.g) - 1.0),
            "pressure_profile_r2": r2,
            "spurious_velocity_rel": float(np.linalg.norm(v, axis=1).max()) / math.sqrt(self.g * self.H),
            "free_surface_flatness_rel": float(tops.std()) / self.d,
            "water_height_m": self.H,
        }
        out.update(self._common())
        return out


@register("dam_break")
class DamBreak(_WaterMetric):
    """Martin & Moyce (1952) surge front. ``front``: [[T, Z], ...] per frame with T = t sqrt(2 g / a),
    Z = x_front / a, x_front = (largest x of an active particle) + d/2 - x_wall (the particle's cell
    face); a = initial column width. ``front_rms_error`` / ``front_max_error``: deviation of Z from the
    table at the table's T values within the simulated range (linear interpolation of the run).
    ``volume_rel``: [[T, V/V0], ...] per frame (V as for ``volume_drift_rel``)."""

    def __init__(self, sim):
        super().__init__(sim)
        p = sim.water
        x = p.x.numpy()[: p.count]
        self.x_wall = float(sim.scene.domain.lo[0])
        self.a = float(x[:, 0].max() + 0.5 * self.d - self.x_wall)
        self.g = float(np.linalg.norm(sim.scene.domain.gravity))
        self.front = []
        self.volume = []  # [[T, V/V0], ...]
        self.ref = load_martin_moyce()["front"]

    def frame(self, sim, fields):
        f = fields["water"]
        live = f["active"] != 0
        if not live.any():
            return
        vrel = self._track_volume(f)
        xf = float(f["position"][live, 0].max()) + 0.5 * self.d - self.x_wall
        T = sim.time * math.sqrt(2.0 * self.g / self.a)
        self.front.append([T, xf / self.a])
        self.volume.append([T, vrel])

    def result(self, sim):
        fr = np.asarray(self.front) if self.front else np.zeros((0, 2))
        out = {"front": [[float(t), float(z)] for t, z in fr], "column_width_m": self.a,
               "volume_rel": [[float(t), float(v)] for t, v in self.volume]}
        if len(fr) >= 2:
            T, Z = self.ref[:, 0], self.ref[:, 1]
            sel = (T >= fr[0, 0]) & (T <= fr[-1, 0])
            if sel.any():
                dev = np.interp(T[sel], fr[:, 0], fr[:, 1]) - Z[sel]
                out["front_rms_error"] = float(np.sqrt(np.mean(dev ** 2)))
                out["front_max_error"] = float(np.max(np.abs(dev)))
                out["front_points_compared"] = int(sel.sum())
        out.update(self._common())
        return out
