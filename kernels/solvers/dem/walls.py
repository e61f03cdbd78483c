"""DEM wall contacts (device code): the laws of :mod:`~warp_sphdem.kernels.solvers.dem.laws` between a
particle and the analytic walls of the scene.

Walls: the faces of the domain box that are solid (``Boundary.open_faces``), the floor except over the
outlet (:func:`guard.in_outlet` at the particle centre; the edge of the opening is not a contact), and
vertical cylinders (``schema.CylinderWall``, two-sided sheets) that move up at ``lift_speed`` from
``lift_start``. Walls have infinite mass (m_eff = m_i), their own friction and restitution, and hold no
liquid bridge: the paper gives eq. 29 for soil particle pairs only and says nothing of the wetting of
its container. Bit w of a particle's wall mask says whether wall w (box faces 0..5, cylinder c at
``WALL_FACES + c``) touched it last step; its tangential spring sits at ``w * stride + i``.
"""

import warp as wp

# forward only: no adjoints are needed, and they triple the CPU compile time
wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.guard import Boundary, face_open, in_outlet, outlet_is_open
from warp_sphdem.kernels.solvers.dem.laws import (ContactParams, damping_coefficient, normal_force,
                                                  onset_approach_speed, rolling_moment, rotate_history,
                                                  tangential_spring)

WALL_PARTNER0 = -2  # box face f -> -2 - f (f = 0..5: x-, x+, y-, y+, z-, z+); cylinder c -> -8 - c
CYL_PARTNER0 = -8
WALL_FACES = wp.constant(6)  # wall bits: box faces 0..5, then the cylinders


@wp.func
def wall_contacts(
    bnd: Boundary,
    cp: ContactParams,
    i: int,
    stride: int,
    xi_: wp.vec3,  # m, particle position
    vi: wp.vec3,  # m/s
    wi: wp.vec3,  # rad/s
    ri: float,  # m
    mi: float,  # kg
    mask_old: int,  # walls touched last step
    wall_xi: wp.array(dtype=wp.vec3),  # m, tangential springs (updated for the walls touched now)
    cyl_a: wp.array(dtype=wp.vec4),  # cx, cy (m), radius (m), friction
    cyl_b: wp.array(dtype=wp.vec4),  # base (m), height (m), lift_start (s), lift_speed (m/s)
    n_cyl: int,
    tm: float,  # s, time at the start of the step
    dt: float,
    f: wp.vec3,  # N, force gathered so far
    tq: wp.vec3,  # N m, torque gathered so far
    mroll: float,  # N m, rolling moment gathered so far
):
    """The wall forces on particle i added to (f, tq, mroll); returns them with the mask of the walls
    touched now."""
    kn = cp.k_n
    kt = cp.kt_ratio * kn
    mask = int(0)
    eta_w = damping_coefficient(cp.ln_e_wall, kn, mi)
    # box faces: the plane of face f at lo[a] (f even) or hi[a] (f odd); normal n points into the wall
    for fc in range(6):
        if face_open(bnd, fc):
            continue
        a = fc // 2
        n = wp.vec3(0.0)
        dist = float(0.0)
        if fc % 2 == 0:
            n[a] = -1.0
            dist = xi_[a] - bnd.lo[a]
        else:
            n[a] = 1.0
            dist = bnd.hi[a] - xi_[a]
        if dist >= ri:
            continue
        if fc == 4 and outlet_is_open(bnd) and (dist < 0.0 or in_outlet(bnd, xi_, 0.0)):
            # over the opening, or already below the floor plane and leaving through it
            continue
        had = (mask_old >> fc) & 1
        kw = fc * stride + i
        xi = wp.vec3(0.0)
        if had != 0:
            xi = wall_xi[kw]
        overlap = ri - dist
        vrel = vi + wp.cross(wi * ri, n)
        vn = wp.dot(vrel, n)
        vt = vrel - n * vn
        fn = normal_force(kn, eta_w, overlap, onset_approach_speed(vn, overlap, dt, 1 - had))
        f -= n * fn
        ft, xi = tangential_spring(rotate_history(xi, n), vt, kt, eta_w * wp.sqrt(cp.kt_ratio),
                                   wp.max(fn, 0.0), cp.mu_wall, dt)
        f += ft
        tq += wp.cross(n * ri, ft)
        if cp.rolling > 0.0:
            mroll += rolling_moment(cp.rolling, ri, overlap, fn)
        wall_xi[kw] = xi
        mask = mask | (1 << fc)

    # vertical cylinders, two-sided: contact with the wall sheet at radius R while the centre is within
    # its current height span
    for ic in range(n_cyl):
        ca = cyl_a[ic]
        cb = cyl_b[ic]
        lift = wp.max(tm - cb[2], 0.0) * cb[3]
        zb = cb[0] + lift
        if xi_[2] < zb or xi_[2] > zb + cb[1]:
            continue
        hx = xi_[0] - ca[0]
        hy = xi_[1] - ca[1]
        rho = wp.sqrt(hx * hx + hy * hy)
        if rho <= 0.0:
            continue
        n = wp.vec3(hx / rho, hy / rho, 0.0)
        dist = ca[2] - rho
        if dist < 0.0:
            n = -n
            dist = -dist
        if dist >= ri:
            continue
        w = WALL_FACES + ic
        had = (mask_old >> w) & 1
        kw = w * stride + i
        xi = wp.vec3(0.0)
        if had != 0:
            xi = wall_xi[kw]
        overlap = ri - dist
        vwall = wp.vec3(0.0, 0.0, wp.where(tm > cb[2], cb[3], 0.0))
        vrel = vi - vwall + wp.cross(wi * ri, n)
        vn = wp.dot(vrel, n)
        vt = vrel - n * vn
        fn = normal_force(kn, eta_w, overlap, onset_approach_speed(vn, overlap, dt, 1 - had))
        f -= n * fn
        ft, xi = tangential_spring(rotate_history(xi, n), vt, kt, eta_w * wp.sqrt(cp.kt_ratio),
                                   wp.max(fn, 0.0), ca[3], dt)
        f += ft
        tq += wp.cross(n * ri, ft)
        if cp.rolling > 0.0:
            mroll += rolling_moment(cp.rolling, ri, overlap, fn)
        wall_xi[kw] = xi
        mask = mask | (1 << w)
    return f, tq, mroll, mask
