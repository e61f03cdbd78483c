"""Boundaries and the divergence guard (device code).

``retire_and_check`` runs once per step over a phase: particles that left through the floor outlet or an
open face of the box are retired (``active = 0``, step recorded), and the guard flags NaN/Inf, a speed
above the bound, or a particle outside the domain (past a solid wall by more than ``margin``). Flags are
written to a small device array that the host reads only every few steps, so the step loop stays free
of host synchronisation.

Status layout (int32): [0] worst code seen (0 ok, 1 non-finite, 2 too fast, 3 outside), [1 + code] the
lowest particle index with that code, numbered across the phases (soil first, then water).
"""

import warp as wp

GUARD_OK = 0
GUARD_NONFINITE = 1
GUARD_SPEED = 2
GUARD_OUTSIDE = 3
GUARD_STATUS_SIZE = 5
GUARD_NO_PARTICLE = 2147483647
OUTLET_CLOSING = wp.constant(2)  # Boundary.outlet_open[0] in the step the supply shuts the outlet


@wp.struct
class Boundary:
    lo: wp.vec3  # m, box lower corner
    hi: wp.vec3  # m, box upper corner
    open_faces: int  # bit f set when face f (x-, x+, y-, y+, z-, z+) is open
    outlet: int  # 1 when the floor has a rectangular opening
    # [0]: 1 open (outlet.open_time passed); 0 shut (before it, or by the supply: water.supply.close_outlet);
    # OUTLET_CLOSING for the one step in which the supply shuts it (see retire_and_check)
    outlet_open: wp.array(dtype=wp.int32)
    outlet_lo: wp.vec2  # m, opening's x, y lower corner
    outlet_hi: wp.vec2  # m
    margin: float  # m, tolerated excursion past a solid wall before the guard trips


@wp.func
def outlet_is_open(b: Boundary):
    return b.outlet != 0 and b.outlet_open[0] == 1


@wp.func
def in_outlet_footprint(b: Boundary, x: wp.vec3, r: float):
    return b.outlet != 0 and x[0] > b.outlet_lo[0] - r and x[0] < b.outlet_hi[0] + r and \
        x[1] > b.outlet_lo[1] - r and x[1] < b.outlet_hi[1] + r


@wp.func
def in_outlet(b: Boundary, x: wp.vec3, r: float):
    return outlet_is_open(b) and in_outlet_footprint(b, x, r)


@wp.func
def face_open(b: Boundary, f: int):
    return (b.open_faces >> f) & 1 != 0


@wp.kernel
def advance_counter(counter: wp.array(dtype=wp.int32), dt: float, open_time: float,
                    outlet_open: wp.array(dtype=wp.int32)):
    """Step number on the device; opens the floor outlet once t = step dt reaches outlet.open_time."""
    n = counter[0] + 1
    counter[0] = n
    if float(n) * dt >= open_time:
        outlet_open[0] = 1


@wp.kernel
def retire_and_check(
    b: Boundary,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32),
    retired_step: wp.array(dtype=wp.int32),
    step: wp.array(dtype=wp.int32),
    speed_limit: float,
    status: wp.array(dtype=wp.int32),
    index_offset: int,
):
    """``index_offset``: added to the particle index written to ``status``, so that one status array tells
    the phases apart (the simulation passes the count of the phases before this one)."""
    i = wp.tid()
    if active[i] == 0:
        return
    xi = x[i]
    vi = v[i]
    r = radius[i]
    s = xi[0] + xi[1] + xi[2] + vi[0] + vi[1] + vi[2]
    if not wp.isfinite(s):
        wp.atomic_max(status, 0, GUARD_NONFINITE)
        wp.atomic_min(status, 1 + GUARD_NONFINITE, index_offset + i)
        return
    # retire: through the floor opening (centre below the floor plane), or fully past an open face. The
    # floor is a plane of no thickness that no particle reaches below except through the opening, so the
    # opening's footprint is widened by the margin: a grain leaving at its edge has no floor contact and
    # can be pushed sideways under the floor by the grains after it; with the bare footprint such a grain
    # is never retired, falls, and trips the outside guard
    gone = False
    passing = b.outlet_open[0] != 0  # open, or shutting in this step
    if (xi[2] < b.lo[2] and passing and in_outlet_footprint(b, xi, r + b.margin)) or \
            (xi[2] < b.lo[2] - r and face_open(b, 4)):
        gone = True
    # the step the supply shuts the outlet: what the floor plane would cut (centre over the opening, where
    # no floor holds it, within r of the plane) is on its way out and leaves, instead of being thrown up by
    # a floor that appears inside it
    if b.outlet_open[0] == OUTLET_CLOSING and xi[2] < b.lo[2] + r and in_outlet_footprint(b, xi, 0.0):
        gone = True
    for a in range(3):
        if xi[a] < b.lo[a] - r and face_open(b, 2 * a):
            gone = True
        if xi[a] > b.hi[a] + r and face_open(b, 2 * a + 1):
            gone = True
    if gone:
        active[i] = 0
        retired_step[i] = step[0]
        return
    if wp.length(vi) > speed_limit:
        wp.atomic_max(status, 0, GUARD_SPEED)
        wp.atomic_min(status, 1 + GUARD_SPEED, index_offset + i)
    m = b.margin
    outside = False
    for a in range(3):
        if xi[a] < b.lo[a] - m and not face_open(b, 2 * a):
            outside = True
        if xi[a] > b.hi[a] + m and not face_open(b, 2 * a + 1):
            outside = True
    if xi[2] < b.lo[2] - m and in_outlet(b, xi, r + m):
        outside = False
    if outside:
        wp.atomic_max(status, 0, GUARD_OUTSIDE)
        wp.atomic_min(status, 1 + GUARD_OUTSIDE, index_offset + i)


@wp.kernel
def outlet_cover(outlet_open: wp.array(dtype=wp.int32), start: int, active: wp.array(dtype=wp.int32)):
    """Wall particles under the floor opening (``active[start + k]``) count until the opening opens."""
    k = wp.tid()
    active[start + k] = wp.where(outlet_open[0] == 1, 0, 1)
