"""Ballistic integrator: particles under gravity alone, no contacts (device code).

For a constant acceleration the update x += v dt + g dt^2 / 2, v += g dt is exact, so the ``free-fall``
scene measures only round-off and driver bookkeeping.
"""

import warp as wp


@wp.kernel
def ballistic_step(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    fixed: wp.array(dtype=wp.int32),
    g: wp.vec3,
    dt: float,
):
    i = wp.tid()
    if active[i] == 0 or fixed[i] != 0:
        return
    vi = v[i]
    x[i] = x[i] + vi * dt + g * (0.5 * dt * dt)
    v[i] = vi + g * dt
