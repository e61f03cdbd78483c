"""The liquid-bridge force under its stable name ``warp_sphdem.cohesion.bridge_force``; the cohesion
model lives in :mod:`warp_sphdem.solvers.cohesion`."""

from warp_sphdem.solvers.cohesion import bridge_force

__all__ = ["bridge_force"]
