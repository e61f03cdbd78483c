"""DEM contact forces (device code): paper section 3.4-3.5, eq. 23-28, plus the liquid bridge of eq. 29.

One thread per particle (in the cell order of the list build) gathers the forces on that particle alone
from its neighbour-list candidates and the walls (no atomics on forces). Both particles of a pair keep
their own history entry; every operation on the
pair is written so that thread j evaluates the exact negation of thread i's terms (``a - b`` against
``b - a``, commutative sums), so action equals reaction bitwise and the two histories stay opposite.

Contact history lives in the entries of the Verlet neighbour list (:mod:`~warp_sphdem.kernels.solvers.dem.neighbors`):
each thread walks its own candidates, evaluates the pair and updates the entry in place (no grid walk, no
slot search, no double buffer: only this thread touches its entries between builds). An entry holds the
partner, the pair state (0: no history, ``SLOT_BRIDGE`` (1): liquid bridge between separated particles,
``SLOT_CONTACT`` (2): overlapping this step), the tangential spring displacement ``xi`` (m, read only in
state 2) and the bridge cache. A candidate that neither touches nor keeps a bridge goes to state 0, which
is the same as having no slot. Walls are analytic: bit w of ``wall_mask[i]`` says whether wall w (box
faces 0..5, cylinder c at ``WALL_FACES + c``) touched particle i last step, and ``wall_xi`` holds its
spring. More candidates than the list capacity is flagged by the list build (the host raises).

Liquid bridges (paper section 3.6, eq. 29; only with ``cohesion`` on). Life cycle, per pair: a bridge
forms when the two particles touch (gap < 0), persists while they separate (the entry is kept in
``SLOT_BRIDGE`` although there is no contact), and ruptures once the gap exceeds
s_c = :func:`~warp_sphdem.kernels.solvers.cohesion.rupture_distance` (V, theta): the entry goes to state 0, and the pair
feels nothing until it touches again. Two particles that never touched have no history, hence no bridge,
however close. The force acts while the bridge exists, at contact too (the toroid of touching spheres,
gap clamped to 0), attractive along the centre line, F = kappa f_sat toroid(V, gap, theta, gamma).
Bridge volume V: :func:`~warp_sphdem.kernels.solvers.cohesion.bridge_volume_from_water` (Shi & McCarthy 2008:
each particle's water w (rho_s / rho_w) V_solid, half to each side, shared equally among its bridges),
with each particle's bridge count taken from the previous step (``nbridge_old``: the pairs this kernel
kept one step earlier; a bridge forming now counts from the next step).
Both threads of a pair compute V, s_c and F from the same commutative expressions, so they agree bitwise
on the rupture and the force. F comes from the per-scene table of
:func:`~warp_sphdem.kernels.solvers.cohesion.bridge_force_tabulated` (trilinear, ~0.05 us on a CPU core; the
per-call toroid solve, ~1 us, ran for every separated bridged pair every step and was most of the wet
step: bench/NOTES.md "Cohesion cost (CPU)"). The value is also cached per entry
(``bvol``, ``bforce``): a pair that stays in contact with an unchanged bridge volume reuses last step's
value, which is the very number a new call would return (the force at contact does not depend on the
overlap); any other bridge is solved again. The cache is a pure function of the pair state, so it is not
part of a checkpoint: an empty cache (volume 0) only means one fresh solve. Saturation: each particle's cohesion scale
f = 1 - saturation (1 - ``saturated_factor``) (the paper's smaller cohesion below the water table), a
pair takes the mean of its two particles' f. Walls hold no bridges: the paper gives eq. 29 for soil
particle pairs only and says nothing of the wetting of its container; wall contacts stay dry.

Walls: the faces of the domain box that are solid (``Boundary.open_faces``), the floor except over the
outlet (:func:`guard.in_outlet` at the particle centre; the edge of the opening is not a contact), and
vertical cylinders (``schema.CylinderWall``) that move up at ``lift_speed`` from ``lift_start``. Walls
have infinite mass (``m_eff = m_i``) and their own friction and restitution.
"""

import inspect

import warp as wp

# forward only: no adjoints are needed, and they triple the CPU compile time
wp.set_module_options({"enable_backward": False})

from warp_sphdem.kernels.solvers.cohesion import (BridgeTable, bridge_force_table_only, bridge_force_tabulated, bridge_volume_from_water,
                       rupture_distance, within_rupture)
from warp_sphdem.kernels.guard import Boundary, face_open, in_outlet, outlet_is_open
from warp_sphdem.kernels.solvers.dem.neighbors import entry_pack
from warp_sphdem.kernels.solvers.dem.neighbors import entry_partner
from warp_sphdem.kernels.solvers.dem.neighbors import entry_state

WALL_PARTNER0 = -2  # box face f -> -2 - f (f = 0..5: x-, x+, y-, y+, z-, z+); cylinder c -> -8 - c
CYL_PARTNER0 = -8
WALL_FACES = wp.constant(6)  # wall bits: box faces 0..5, then the cylinders
SLOT_BRIDGE = wp.constant(1)  # slot state: liquid bridge between separated particles
SLOT_CONTACT = wp.constant(2)  # slot state: overlapping (in contact) this step


@wp.struct
class ContactParams:
    k_n: float  # N/m, normal spring (eq. 24)
    kt_ratio: float  # k_t / k_n
    ln_e: float  # ln of the particle-particle restitution (eq. 26)
    ln_e_wall: float  # ln of the wall restitution
    mu: float  # particle-particle Coulomb coefficient (eq. 25)
    mu_wall: float  # box walls
    rolling: float  # Fukumoto lambda (eq. 28); 0 switches rolling friction off
    capacity: int  # neighbour-list entries per particle
    cohesion: int  # 1: liquid bridges (eq. 29)
    kappa: float  # eq. 29 conversion factor
    water_content: float  # kg water / kg solids
    density_ratio: float  # rho_s / rho_w
    contact_angle: float  # rad
    surface_tension: float  # N/m
    saturated_factor: float  # cohesion of saturated soil relative to dry-unsaturated (section 5.2)
    bridge_search: float  # m, largest rupture distance: gaps beyond it never hold a bridge


@wp.func
def damping_coefficient(ln_e: float, k: float, m_eff: float):
    """Normal dashpot eta (paper eq. 26) in N s/m that gives restitution e = exp(ln_e) to a linear
    spring k with the pair's effective mass m_eff = m_i m_j / (m_i + m_j) (m_i against a wall).

    eta = -2 ln(e) sqrt(k m_eff / (ln^2 e + pi^2)). The paper prints 2 m_i m_j / (m_i + m_j) under the
    root, which is the particle mass of an equal pair; with that the restitution of a pair would not be
    e, so the effective mass is used (the form of Tsuji et al. 1992 / Cundall & Strack 1979)."""
    return -2.0 * ln_e * wp.sqrt(k * m_eff / (ln_e * ln_e + wp.pi * wp.pi))


@wp.func
def effective_mass(m_i: float, m_j: float):
    """m_i m_j / (m_i + m_j) in kg; a non-positive m_j marks an immovable partner (wall, fixed particle)."""
    if m_j <= 0.0:
        return m_i
    return m_i * m_j / (m_i + m_j)


@wp.func
def normal_force(k: float, eta: float, overlap: float, vn: float):
    """Signed normal force magnitude in N, positive repulsive (paper eq. 24): k delta + eta v_n, with v_n
    the approach speed (m/s). Slightly tensile at the end of a damped contact: that is what makes eq. 26
    exact; the friction and rolling laws use only its compressive part."""
    return k * overlap + eta * vn


@wp.func
def onset_approach_speed(vn: float, overlap: float, dt: float, new_contact: int):
    """Approach speed (m/s) for the dashpot. In the first step of a contact only the part of the step
    spent overlapping counts (at most overlap / dt): the contact began inside the step, and charging the
    whole step's dashpot impulse biases the restitution by O(zeta omega dt)."""
    if new_contact != 0 and vn > 0.0 and vn * dt > overlap:
        return overlap / dt
    return vn


@wp.func
def rotate_history(xi: wp.vec3, n: wp.vec3):
    """Project the stored tangential displacement (m) onto the current tangent plane (normal n) keeping
    its length, so a rotating contact keeps its spring (Luding 2008, Granular Matter 10:235, sec. 2.2)."""
    l0 = wp.length(xi)
    t = xi - n * wp.dot(n, xi)
    l1 = wp.length(t)
    if l1 > 0.0:
        return t * (l0 / l1)
    return wp.vec3(0.0)


@wp.func
def tangential_spring(xi: wp.vec3, vt: wp.vec3, kt: float, etat: float, fn: float, mu: float, dt: float):
    """Cundall & Strack (1979, Geotechnique 29:47) tangential spring-dashpot with Coulomb cap (the
    standard form of paper eq. 25). ``xi`` is the rotated history (m), ``vt`` the tangential slip velocity
    of this particle relative to the partner at the contact (m/s), ``fn`` >= 0 the normal force (N).

    Returns (force on this particle in N, updated history in m). While |F_t| > mu F_n the contact slides:
    the force is capped and the spring is reset to the length that gives exactly the capped force."""
    xi1 = xi + vt * dt
    f = -kt * xi1 - etat * vt
    cap = mu * fn
    fl = wp.length(f)
    if fl > cap:
        if fl > 0.0:
            f = f * (cap / fl)
        else:
            f = wp.vec3(0.0)
        if kt > 0.0:
            xi1 = -(f + etat * vt) / kt
        else:
            xi1 = wp.vec3(0.0)
    return f, xi1


@wp.func
def rolling_moment(rolling: float, radius: float, cap_height: float, fn: float):
    """Magnitude (N m) of the Fukumoto et al. rolling resistance (paper eq. 28): lambda sqrt(L (2 r - L))
    |F_n|, with L the overlap cap height of this particle; it acts against the particle's spin and is
    applied by the integrator so that it can stop the spin but never reverse it."""
    L = wp.min(wp.max(cap_height, 0.0), radius)
    return rolling * wp.sqrt(L * (2.0 * radius - L)) * wp.max(fn, 0.0)


@wp.func
def saturation_factor(saturation: float, saturated_factor: float):
    """Cohesion scale of a particle (dimensionless): 1 when unsaturated, ``saturated_factor`` when
    saturated, linear in between (paper section 5.2: smaller cohesion below the water table)."""
    return 1.0 - saturation * (1.0 - saturated_factor)


_CONTACT_KERNELS = {}
_HAS_MAXNREG = "cuda_max_registers" in inspect.signature(wp.kernel).parameters


def contact_forces_kernel(table_only: bool = False, fast_math: bool = False, max_registers: int | None = None,
                          early_gather: bool = False):
    """The contact kernel (cached per variant). ``table_only``: bridges from
    :func:`~warp_sphdem.kernels.solvers.cohesion.bridge_force_table_only`, without the per-call toroid solve compiled
    in (for scenes whose bridges all lie inside the table: the host decides, ``warp_sphdem.solvers.dem``); else
    ``bridge_force_tabulated``, which falls back to the solve outside the table. ``fast_math``: the
    module option of that name (approximate division and square root; benchmarks only). ``max_registers``:
    CUDA ``__maxnreg__`` for the kernel (``cuda_max_registers`` of Warp >= 1.20; ignored where the installed
    Warp lacks it), trading spills for occupancy. ``early_gather``: with cohesion, load the partner's bridge
    count and saturation right after its index, beside its position, so that those gathers do not wait for
    the distance test (same arithmetic, bitwise the same forces; a benchmark variant)."""
    key = (bool(table_only), bool(fast_math), max_registers if _HAS_MAXNREG else None, bool(early_gather))
    if key in _CONTACT_KERNELS:
        return _CONTACT_KERNELS[key]
    bridge_force = bridge_force_table_only if table_only else bridge_force_tabulated

    reg = {"cuda_max_registers": int(max_registers)} if max_registers and _HAS_MAXNREG else {}

    @wp.kernel(enable_backward=False, module="unique", module_options={"fast_math": fast_math}, **reg)
    def contact_forces(
        bnd: Boundary,
        cp: ContactParams,
        bt: BridgeTable,  # per-scene toroid table (cohesion only; kernels.cohesion)
        order: wp.array(dtype=wp.int32),  # particle at each list position (cell order of the last build)
        count: wp.array(dtype=wp.int32),  # valid entries per position
        entry: wp.array(dtype=wp.int32),  # 4 j + state, at s * stride + t (kernels.dem_neighbors)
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
            nb_j = int(0)
            sat_j = float(0.0)
            if wp.static(early_gather):
                if cp.cohesion != 0:
                    nb_j = nbridge_old[j]
                    sat_j = saturation[j]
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
                    if not wp.static(early_gather):
                        nb_j = nbridge_old[j]
                    vol = bridge_volume_from_water(cp.water_content, ri, rj, cp.density_ratio, 1.0,
                                                   nb_i, nb_j)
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
                        if not wp.static(early_gather):
                            sat_j = saturation[j]
                        fs = 0.5 * (fi_sat + saturation_factor(sat_j, cp.saturated_factor))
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

        # box faces: the plane of face f at lo[a] (f even) or hi[a] (f odd); normal n points into the wall
        mask_old = wall_mask[i]
        mask = int(0)
        ln_w = cp.ln_e_wall
        eta_w = damping_coefficient(ln_w, kn, mi)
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
        tm = float(time[0])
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

        if mask != mask_old:
            wall_mask[i] = mask
        force[i] = f
        torque[i] = tq
        roll[i] = mroll
        nbridge_new[i] = nbr

    _CONTACT_KERNELS[key] = contact_forces
    return contact_forces


def contact_kernel_variant(kernel, **changes):
    """The kernel of :func:`contact_forces_kernel` that differs from ``kernel`` (one it made) only in
    ``changes`` (its keyword arguments): how benchmarks and tests swap a variant into a DEM solver."""
    key = next(k for k, v in _CONTACT_KERNELS.items() if v is kernel)
    opts = dict(zip(("table_only", "fast_math", "max_registers", "early_gather"), key))
    return contact_forces_kernel(**{**opts, **changes})


@wp.kernel
def max_rupture_distance(volume: float, contact_angle: float, out: wp.array(dtype=float)):
    """Evaluates the cohesion model's rupture distance (m) once, for the neighbour-search reach."""
    out[0] = rupture_distance(volume, contact_angle)
