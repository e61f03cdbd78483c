"""Soil particles under gravity alone (``modules.dem = false``): the ``free-fall`` scene's solver."""

from __future__ import annotations

import warp as wp

from warp_sphdem.kernels.solvers.ballistic import ballistic_step
from warp_sphdem.solvers.base import Solver
from warp_sphdem.state import Particles

__all__ = ["BallisticSolver"]


class BallisticSolver(Solver):
    def __init__(self, model, state, control):
        self.p = Particles(model.soil, state.soil)
        self.gravity = model.gravity
        self.output_interval = float(model.scene.time.output_interval)

    def dt_suggested(self) -> float:
        return self.output_interval

    def step(self, dt: float):
        p = self.p
        if p.count:
            wp.launch(ballistic_step, dim=p.count, inputs=[p.x, p.v, p.active, p.fixed, self.gravity, float(dt)],
                      device=p.device)
