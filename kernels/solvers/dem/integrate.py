"""DEM time integration (device code): symplectic Euler (kick-drift leapfrog) for translation and rotation.

    v <- v + (F / m + g) dt,   x <- x + v dt             (paper eq. 20, positions from the new velocity)
    omega <- omega + (T / I) dt, I = 2/5 m r^2            (paper eq. 22/27, spheres)

then the Fukumoto rolling moment (eq. 28), gathered by the contact kernel as a magnitude ``roll`` that acts
against the spin, removes at most the spin there is: |omega| shrinks by min(|omega|, roll dt / I), so it
stops a rolling particle within a step but never reverses it nor adds energy.

Symplectic Euler is the velocity form of leapfrog (v is the half-step velocity): second-order accurate
in positions for conservative forces, stable for a linear spring while omega dt < 2, and with a bounded
energy error (no drift), which is why DEM codes use it.
"""

import warp as wp

# forward only: no adjoints are needed, and they triple the CPU compile time
wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.solvers.dem.neighbors import list_stale


@wp.func
def sphere_inertia(m: float, r: float):
    """Moment of inertia of a solid sphere, kg m^2: I = 2/5 m r^2."""
    return 0.4 * m * r * r


@wp.func
def spin_after_rolling(w: wp.vec3, roll_moment: float, inertia: float, dt: float):
    """Rolling resistance (paper eq. 28) applied as a spin decrement that cannot reverse the spin."""
    s = wp.length(w)
    if s <= 0.0:
        return w
    dw = roll_moment * dt / inertia
    if dw >= s:
        return wp.vec3(0.0)
    return w * ((s - dw) / s)


@wp.kernel
def integrate(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    omega: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32),
    fixed: wp.array(dtype=wp.int32),
    force: wp.array(dtype=wp.vec3),
    torque: wp.array(dtype=wp.vec3),
    roll: wp.array(dtype=float),
    external_force: wp.array(dtype=wp.vec3),
    gravity: wp.vec3,
    rotation: int,
    dt: float,
    time: wp.array(dtype=wp.float64),
    x_build: wp.array(dtype=wp.vec3),  # m, positions at the last Verlet-list build
    half_skin2: float,  # m^2, (skin / 2)^2
    stale: wp.array(dtype=wp.int32),  # set to 1 when the list must be rebuilt before the next step
):
    i = wp.tid()
    if i == 0:
        time[0] = time[0] + wp.float64(dt)
    if active[i] == 0:
        if list_stale(0, x[i], x_build[i], half_skin2):  # retired since the build: drop it from the lists
            stale[0] = 1
        return
    if fixed[i] != 0:
        return
    m = mass[i]
    # external_force: fluid drag + buoyancy from the coupling, frozen over the DEM sub-steps (N)
    vi = v[i] + ((force[i] + external_force[i]) / m + gravity) * dt
    v[i] = vi
    xn = x[i] + vi * dt
    x[i] = xn
    # the Verlet-list displacement test of the next step, fused here: it saves that step a memset and a
    # pass over x and x_build
    if list_stale(1, xn, x_build[i], half_skin2):
        stale[0] = 1
    if rotation != 0:
        inertia = sphere_inertia(m, radius[i])
        w = omega[i] + torque[i] * (dt / inertia)
        omega[i] = spin_after_rolling(w, roll[i], inertia, dt)
    else:
        omega[i] = wp.vec3(0.0)
