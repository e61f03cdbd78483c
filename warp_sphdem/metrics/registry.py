"""Scene metrics: plugins named in ``scene.metrics`` and evaluated on each output frame.

A plugin is a class registered with :func:`register`; the driver builds it as ``Plugin(sim)``, calls
``frame(sim, fields)`` with the host copies of the frame's fields (``fields[phase][name]``, the
``active`` flags always included) and ``result(sim)`` at the end, whose dict is merged into
``summary.json``'s ``metrics``. Plugins add what they need to ``needs`` (field names) so the driver
fetches those even when the scene does not write them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["register", "make_metrics", "METRICS"]

METRICS: dict = {}


def register(name: str):
    def deco(cls):
        METRICS[name] = cls
        return cls
    return deco


def make_metrics(sim) -> list:
    from importlib import import_module

    # plugins live beside their solvers; importing registers them
    for mod in ("warp_sphdem.metrics.dem", "warp_sphdem.metrics.sph", "warp_sphdem.metrics.coupled"):
        try:
            import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise
    out = []
    for name in sim.scene.scene.metrics:
        if name not in METRICS:
            from warp_sphdem.scene.config import SceneError

            raise SceneError(f"{sim.scene.scene.name}: scene.metrics: unknown metric '{name}'; "
                             f"allowed: {', '.join(sorted(METRICS))}")
        out.append(METRICS[name](sim))
    return out


@register("free_fall")
class FreeFall:
    """``max_position_error_m``: largest distance between integrated and analytic x0 + v0 t + g t^2 / 2."""

    needs = ("position",)

    def __init__(self, sim):
        p = sim.soil
        self.x0 = p.x.numpy()[: p.count].astype(np.float64)
        self.v0 = p.v.numpy()[: p.count].astype(np.float64)
        self.g = np.asarray(sim.scene.domain.gravity, dtype=np.float64) if sim.scene.modules.gravity else np.zeros(3)
        self.err = 0.0

    def frame(self, sim, fields):
        f = fields["soil"]
        t = sim.time
        exact = self.x0 + self.v0 * t + 0.5 * self.g * t * t
        live = f["active"] != 0
        if live.any():
            e = np.linalg.norm(f["position"][live].astype(np.float64) - exact[live], axis=1)
            self.err = max(self.err, float(e.max()))

    def result(self, sim):
        return {"max_position_error_m": self.err}
