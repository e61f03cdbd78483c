"""The divergence guard's host side: the speed bound, reading the guard flags back and the message a run
stops with.

Each step, every particle passes :func:`warp_sphdem.kernels.guard.retire_and_check`, which retires particles
that left through an open face or the outlet and flags a non-finite state, a speed above the bound, or a
position past a solid wall, keeping the lowest particle index per cause. The flags gather on the device
between two checks (``time.guard_interval`` steps), so the step itself never synchronises; :func:`read`
fetches them once and decodes the phase from the index, which numbers the particles across the phases in
order (soil, then water).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warp_sphdem.kernels import guard as gk

__all__ = ["Diverged", "GuardTrip", "CAUSES", "speed_limit", "reset", "read", "describe"]


class Diverged(RuntimeError):
    """The divergence guard tripped; the message names phase, particle, step and the likely cause."""


@dataclass
class GuardTrip:
    phase: str
    code: int  # kernels.guard.GUARD_*
    particle: int  # index within the phase
    step: int
    time: float  # s


# guard code -> (what was found, its likely cause)
CAUSES = {
    gk.GUARD_NONFINITE: ("a non-finite (NaN/Inf) position or velocity",
                         "time step too large for the contact stiffness, sound speed or viscosity, "
                         "or a failed pressure solve"),
    gk.GUARD_SPEED: ("a speed above the bound of {limit:.3g} m/s",
                     "time step too large for the stiffness (energy is being created), or overlapping "
                     "initial particles"),
    gk.GUARD_OUTSIDE: ("a position outside the domain past a solid wall",
                       "particles tunnel through walls: time step too large for the wall stiffness"),
}


def speed_limit(scene, phases: dict) -> float:
    """The speed bound, m/s: ``time.speed_limit``, or else well above any speed the scene can reach by
    falling through its own height (20 sqrt(2 g H)) or start with (10 times the largest initial speed)."""
    t = scene.time
    if t.speed_limit > 0:
        return t.speed_limit
    ext = scene.domain.extent
    gmag = float(np.linalg.norm(np.asarray(scene.domain.gravity)))
    vmax0 = 0.0
    for p in phases.values():
        if p.count:
            vmax0 = max(vmax0, float(np.abs(p.v.numpy()).max()))
    return max(20.0 * math.sqrt(2.0 * gmag * max(ext)), 10.0 * vmax0, 1.0)


def reset(status: wp.array):
    """Clear the flags: no cause, no particle."""
    s = np.full(gk.GUARD_STATUS_SIZE, gk.GUARD_NO_PARTICLE, dtype=np.int32)
    s[0] = gk.GUARD_OK
    status.assign(s)


def read(status: wp.array, phases: dict, step: int, time: float) -> GuardTrip | None:
    """The trip the flags record, or None (one host synchronisation)."""
    s = status.numpy()
    if s[0] == gk.GUARD_OK:
        return None
    code = int(s[0])
    idx = int(s[1 + code])
    phase = next(iter(phases), "soil")
    for name, p in phases.items():
        if idx < p.count:
            phase = name
            break
        idx -= p.count
    return GuardTrip(phase=phase, code=code, particle=idx, step=step, time=time)


def describe(trip: GuardTrip, phases: dict, *, limit: float, guard_interval: int, dt: float,
             substeps: int) -> str:
    """One line: phase, particle id, its position and velocity now, what was found and its likely cause."""
    what, cause = CAUSES.get(trip.code, ("an unknown failure", "unknown"))
    what = what.format(limit=limit)
    p = phases.get(trip.phase)
    pid, where = trip.particle, ""
    if p is not None and trip.particle < p.count:
        pid = int(p.ids.numpy()[trip.particle])
        xv = p.x.numpy()[trip.particle]
        vv = p.v.numpy()[trip.particle]
        where = (f" at x = ({xv[0]:.4g}, {xv[1]:.4g}, {xv[2]:.4g}) m, "
                 f"v = ({vv[0]:.3g}, {vv[1]:.3g}, {vv[2]:.3g}) m/s")
    n = int(guard_interval)
    # the flags gather over the steps between two checks, the lowest index winning: the particle named
    # had the failure at one of those steps, its position and velocity are those of now
    when = "" if n <= 1 else (f" (flagged within the last {n} steps, the lowest index flagged; its state "
                              f"now; time.guard_interval = 1 stops at the first)")
    return (f"diverged at step {trip.step} (t = {trip.time:.6g} s): {trip.phase} particle {pid}{where} has {what}"
            f"{when}; likely cause: {cause} (dt = {dt:.4g} s, {substeps} DEM sub-steps)")
