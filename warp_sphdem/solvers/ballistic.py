"""Soil particles under gravity alone (``modules.dem = false``): the ``free-fall`` scene's solver."""

from __future__ import annotations

import warp as wp

from warp_sphdem.kernels.solvers.ballistic import ballistic_step

__all__ = ["BallisticSolver"]


class BallisticSolver:
    def __init__(self, sim, particles):
        self.sim = sim
        self.p = particles

    def dt_limit(self) -> float:
        return float("inf")

    def dt_suggested(self) -> float:
        return self.sim.scene.time.output_interval

    def limit_reason(self) -> str:
        return "no stability limit"

    def step(self, dt: float):
        p = self.p
        if p.count:
            wp.launch(ballistic_step, dim=p.count, inputs=[p.x, p.v, p.active, p.fixed, self.sim.gravity, float(dt)],
                      device=p.device)

    def substeps(self, dt: float, n: int):
        """``n`` steps of ``dt / n`` s (the soil-solver interface of DemSolver.substeps)."""
        for _ in range(n):
            self.step(dt / n)

    def stats(self) -> dict:
        return {}
