"""DEM contact forces (device code): paper section 3.4-3.5, eq. 23-28, with the liquid bridge of eq. 29.

One thread per particle (in the cell order of the list build) gathers the forces on that particle alone
from its neighbour-list candidates (:mod:`~warp_sphdem.kernels.solvers.dem.neighbors`) and the walls
(:mod:`~warp_sphdem.kernels.solvers.dem.walls`): no atomics on forces. Both particles of a pair keep their
own history entry, and every operation on the pair is written so that thread j evaluates the exact
negation of thread i's terms (``a - b`` against ``b - a``, commutative sums): action equals reaction
bitwise and the two histories stay opposite. Each thread updates its own entries in place (only it
touches them between builds). An entry holds the partner, the pair state (0: no history,
``SLOT_BRIDGE``: liquid bridge between separated particles, ``SLOT_CONTACT``: overlapping this step),
the tangential spring ``xi`` (m, state 2 only) and the bridge cache. A candidate that neither touches
nor keeps a bridge returns to state 0, the same as having no entry.

Liquid bridges (paper section 3.6, eq. 29; ``cohesion`` on): a bridge forms when two particles touch,
persists while they separate, and ruptures once the gap exceeds s_c (V, theta) (Lian, Thornton & Adams
1993; :func:`~warp_sphdem.kernels.solvers.cohesion.rupture_distance`); then the pair feels nothing until
it touches again, and two particles that never touched have no bridge however close. The force acts
while the bridge exists, at contact too (gap clamped to 0): F = kappa f_sat toroid(V, gap, theta,
gamma) along the centre line. V follows Shi & McCarthy (2008)
(:func:`~warp_sphdem.kernels.solvers.cohesion.bridge_volume_from_water`) with each particle's bridge count
from the previous step (``nbridge_old``); f_sat is the mean of the two particles' saturation scales
(section 5.2). The toroid comes from the per-scene table (:mod:`~warp_sphdem.kernels.solvers.cohesion_table`)
and is cached per entry (``bvol``, ``bforce``): a pair still in contact with an unchanged volume reuses the
very number a new evaluation would return (the force at contact does not depend on the overlap). The
cache is a pure function of the pair state, so it is not part of a checkpoint.
"""

import warp as wp

# forward only: no adjoints are needed, and they triple the CPU compile time
wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.guard import Boundary
from warp_sphdem.kernels.solvers.cohesion_table import BridgeTable, bridge_force_table_only, bridge_force_tabulated
from warp_sphdem.kernels.solvers.cohesion import bridge_volume_from_water, rupture_distance, within_rupture
from warp_sphdem.kernels.solvers.dem.laws import (ContactParams, damping_coefficient, effective_mass,
                                                  normal_force, onset_approach_speed, rolling_moment,
                                                  rotate_history, saturation_factor, tangential_spring)
from warp_sphdem.kernels.solvers.dem.neighbors import entry_pack, entry_partner, entry_state
from warp_sphdem.kernels.solvers.dem.walls import wall_contacts

SLOT_BRIDGE = wp.constant(1)  # slot state: liquid bridge between separated particles
SLOT_CONTACT = wp.constant(2)  # slot state: overlapping (in contact) this step

_CONTACT_KERNELS = {}


def contact_forces_kernel(table_only: bool = False):
    """The contact kernel (one module each). ``table_only``: bridge forces from
    :func:`~warp_sphdem.kernels.solvers.cohesion_table.bridge_force_table_only`, without the per-call toroid
    solve compiled in (its code and registers), for scenes whose bridges all lie inside the table (the
    host decides: :func:`warp_sphdem.solvers.cohesion.table_covers`); else ``bridge_force_tabulated``,
    which falls back to the solve outside the table."""
    table_only = bool(table_only)
    if table_only in _CONTACT_KERNELS:
        return _CONTACT_KERNELS[table_only]
    bridge_force = bridge_force_table_only if table_only else bridge_force_tabulated

    @wp.kernel(enable_backward=False, module="unique")
    def contact_forces(
        bnd: Boundary,
        cp: ContactParams,
        bt: BridgeTable,  # per-scene toroid table (cohesion only)
        order: wp.array(dtype=wp.int32),  # particle at each list position (cell order of the last build)
        count: wp.array(dtype=wp.int32),  # valid entries per position
        entry: wp.array(dtype=wp.int32),  # 4 j + state, at s * stride + t (dem.neighbors)
        xi_h: wp.array(dtype=wp.vec3),  # m, tangential spring per entry (state SLOT_CONTACT only)
        bvol: wp.array(dtype=float),  # m^3, bridge volume of the cached force (cohesion only)
        bforce: wp.array(dtype=float),  # N, cached toroid force (kappa and saturation not applied)
        stride: int,
        wall_mask: wp.array(dtype=wp.int32),  # bit w: wall w (faces 0..5, cylinders 6..) in contact last step
        wall_xi: wp.array(dtype=wp.vec3),  # m, tangential spring of wall w at w * stride + i
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        omega: wp.array(dtype=wp.vec3),
        radius: wp.array(dtype=float),
        mass: wp.array(dtype=float),
        active: wp.array(dtype=wp.int32),
        fixed: wp.array(dtype=wp.int32),
        saturation: wp.array(dtype=float),
        cyl_a: wp.array(dtype=wp.vec4),  # cx, cy (m), radius (m), friction
        cyl_b: wp.array(dtype=wp.vec4),  # base (m), height (m), lift_start (s), lift_speed (m/s)
        n_cyl: int,
        time: wp.array(dtype=wp.float64),  # s, time at the start of this step
        dt: float,
        nbridge_old: wp.array(dtype=wp.int32),
        nbridge_new: wp.array(dtype=wp.int32),
        force: wp.array(dtype=wp.vec3),
        torque: wp.array(dtype=wp.vec3),
        roll: wp.array(dtype=float),
    ):
        t = wp.tid()
        i = order[t]
        cnt = count[t]
        if active[i] == 0 or fixed[i] != 0:
            # no history for a particle that does not move (its partners keep theirs)
            for s in range(cnt):
                k = s * stride + t
                e = entry[k]
                if entry_state(e) != 0:
                    entry[k] = entry_pack(entry_partner(e), 0)
            wall_mask[i] = 0
            force[i] = wp.vec3(0.0)
            torque[i] = wp.vec3(0.0)
            roll[i] = 0.0
            nbridge_new[i] = 0
            return
        xi_ = x[i]
        vi = v[i]
        wi = omega[i]
        ri = radius[i]
        mi = mass[i]
        kn = cp.k_n
        kt = cp.kt_ratio * kn
        f = wp.vec3(0.0)
        tq = wp.vec3(0.0)
        mroll = float(0.0)
        nbr = int(0)
        fi_sat = saturation_factor(saturation[i], cp.saturated_factor)
        nb_i = int(0)
        if cp.cohesion != 0:
            nb_i = nbridge_old[i]

        for s in range(cnt):
            k = s * stride + t
            e = entry[k]
            j = entry_partner(e)
            state = entry_state(e)
            d = x[j] - xi_
            rj = radius[j]
            dist2 = wp.dot(d, d)
            lim = ri + rj + cp.bridge_search
            new_state = int(0)
            if dist2 < lim * lim and dist2 != 0.0:
                dist = wp.sqrt(dist2)
                n = d / dist
                gap = dist - (ri + rj)
                bridged = cp.cohesion != 0 and (state != 0 or gap < 0.0)
                vol = float(0.0)
                if bridged:
                    vol = bridge_volume_from_water(cp.water_content, ri, rj, cp.density_ratio, 1.0,
                                                   nb_i, nbridge_old[j])
                # apart: only an existing bridge short of rupture keeps the pair
                keep = gap < 0.0 or (bridged and within_rupture(gap, vol, cp.contact_angle))
                if keep:
                    mj = mass[j]
                    if fixed[j] != 0:
                        mj = 0.0
                    meff = effective_mass(mi, mj)
                    if bridged:
                        fb = float(0.0)
                        cached = False
                        if gap < 0.0 and state == SLOT_CONTACT:
                            if bvol[k] == vol:
                                fb = bforce[k]
                                cached = True
                        if not cached:
                            fb = bridge_force(bt, ri, rj, gap, vol, cp.surface_tension)
                            bvol[k] = vol
                            bforce[k] = fb
                        fs = 0.5 * (fi_sat + saturation_factor(saturation[j], cp.saturated_factor))
                        f += n * (cp.kappa * fs * fb)
                        nbr += 1
                    if gap < 0.0:
                        overlap = -gap
                        xi = wp.vec3(0.0)
                        if state == SLOT_CONTACT:
                            xi = xi_h[k]
                        vrel = vi - v[j] + wp.cross(wi * ri + omega[j] * rj, n)
                        vn = wp.dot(vrel, n)
                        vt = vrel - n * vn
                        eta = damping_coefficient(cp.ln_e, kn, meff)
                        vn_d = onset_approach_speed(vn, overlap, dt, wp.where(state != SLOT_CONTACT, 1, 0))
                        fn = normal_force(kn, eta, overlap, vn_d)
                        f -= n * fn
                        ft, xi = tangential_spring(rotate_history(xi, n), vt, kt,
                                                   eta * wp.sqrt(cp.kt_ratio), wp.max(fn, 0.0), cp.mu, dt)
                        f += ft
                        tq += wp.cross(n * ri, ft)
                        if cp.rolling > 0.0:
                            mroll += rolling_moment(cp.rolling, ri, overlap * rj / (ri + rj), fn)
                        xi_h[k] = xi
                        new_state = SLOT_CONTACT
                    else:
                        new_state = SLOT_BRIDGE
            if new_state != state:
                entry[k] = entry_pack(j, new_state)

        mask_old = wall_mask[i]
        f, tq, mroll, mask = wall_contacts(bnd, cp, i, stride, xi_, vi, wi, ri, mi, mask_old, wall_xi, cyl_a, cyl_b,
                                           n_cyl, float(time[0]), dt, f, tq, mroll)
        if mask != mask_old:
            wall_mask[i] = mask
        force[i] = f
        torque[i] = tq
        roll[i] = mroll
        nbridge_new[i] = nbr

    _CONTACT_KERNELS[table_only] = contact_forces
    return contact_forces


@wp.kernel
def max_rupture_distance(volume: float, contact_angle: float, out: wp.array(dtype=float)):
    """Evaluates the cohesion model's rupture distance (m) once, for the neighbour-search reach."""
    out[0] = rupture_distance(volume, contact_angle)
