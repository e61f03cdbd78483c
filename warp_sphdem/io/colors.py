"""Colours of the outputs: the fields a picture can be coloured by, their fixed ranges, and the colormaps.

The range of each field is fixed from the scene, not from the data, so that every frame of a run and every
run of one scene share one scale (the USD ``displayColor`` of :mod:`warp_sphdem.io.usd` and the PNGs of
:mod:`warp_sphdem.io.render` alike): velocities up to the free-fall speed sqrt(2 g H) of the column height
H, pressure up to the hydrostatic rho_w g H, fractions in [0, 1]. The colormaps are matplotlib's viridis and
coolwarm, sampled at 11 points and interpolated linearly, so that neither writer needs matplotlib.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["COLOR_FIELDS", "colormap", "derive_field", "color_range"]

COLOR_FIELDS = ("vz", "speed", "pressure", "porosity", "saturation", "id")

# colormap anchors sampled from matplotlib's viridis and coolwarm (11 points, linear between them)
_CMAPS = {
    "viridis": np.array([
        [0.267, 0.0049, 0.3294], [0.2826, 0.1409, 0.4575], [0.2539, 0.2653, 0.53], [0.2068, 0.3718, 0.5531],
        [0.1636, 0.4711, 0.5581], [0.1276, 0.5669, 0.5506], [0.1347, 0.6586, 0.5176], [0.2669, 0.7488, 0.4406],
        [0.4775, 0.8214, 0.3182], [0.7414, 0.8734, 0.1496], [0.9932, 0.9062, 0.1439]]),
    "coolwarm": np.array([
        [0.2298, 0.2987, 0.7537], [0.3483, 0.4657, 0.8883], [0.4839, 0.622, 0.9748], [0.6193, 0.7441, 0.9989],
        [0.7536, 0.8302, 0.9609], [0.8674, 0.8644, 0.8626], [0.9473, 0.7947, 0.717], [0.9685, 0.674, 0.5566],
        [0.9318, 0.5191, 0.4065], [0.8394, 0.3219, 0.2649], [0.7057, 0.0156, 0.1502]]),
}
_CMAPS["coolwarm_r"] = _CMAPS["coolwarm"][::-1].copy()


def colormap(values, lo: float, hi: float, name: str = "viridis") -> np.ndarray:
    """RGB in [0, 1], shape (N, 3), of ``values`` mapped linearly from [lo, hi] (clipped)."""
    table = _CMAPS[name]
    v = np.asarray(values, dtype=np.float64)
    s = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    s = np.where(np.isfinite(s), s, 0.0) * (len(table) - 1)
    i = np.minimum(s.astype(np.int64), len(table) - 2)
    w = (s - i)[:, None]
    return (table[i] * (1.0 - w) + table[i + 1] * w).astype(np.float32)


def derive_field(arrays: dict, name: str):
    """A per-particle field of one phase's frame arrays: ``vz`` and ``speed`` from ``velocity``, others as
    stored. None when the frame lacks it."""
    if name == "vz":
        return arrays["velocity"][:, 2] if "velocity" in arrays else None
    if name == "speed":
        return np.linalg.norm(arrays["velocity"], axis=1) if "velocity" in arrays else None
    return arrays.get(name)


def _column_height(scene) -> float:
    """Fall height for the colour ranges: top of the particle regions above the floor (m)."""
    floor = scene.domain.lo[2]
    tops = []
    for r in scene.regions:
        if r.shape == "box":
            tops.append(r.hi[2])
        elif r.shape == "cylinder":
            tops.append(r.center[2] + r.height)
        elif r.shape == "sphere":
            tops.append(r.center[2] + r.radius)
        elif r.points:
            tops.append(max(p[2] for p in r.points))
    h = (max(tops) - floor) if tops else 0.0
    return h if h > 0 else scene.domain.extent[2]


def color_range(scene, name: str, *, max_id: int = 0):
    """(lo, hi, colormap, label) of a colour field, fixed from the scene (see the module's docstring)."""
    g = float(np.linalg.norm(scene.domain.gravity)) or 9.81
    h = _column_height(scene)
    vref = math.sqrt(2.0 * g * h)
    if name == "vz":
        # reversed so that falling (negative vz) is warm, as the paper's downward-velocity figures
        return -vref, vref, "coolwarm_r", "v_z [m/s] (negative = downward)"
    if name == "speed":
        return 0.0, vref, "viridis", "speed [m/s]"
    if name == "pressure":
        return 0.0, scene.water.density * g * h, "viridis", "pressure [Pa]"
    if name in ("porosity", "saturation"):
        return 0.0, 1.0, "viridis", name
    if name == "id":
        return 0.0, float(max(max_id, 1)), "viridis", "particle id"
    raise ValueError(name)
