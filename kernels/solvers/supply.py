"""Groundwater supply (device code; host side :mod:`warp_sphdem.solvers.supply`).

Water particles retired through the outlet (and any reserve) are the supply's pool: each step (while
the schedule is on) ``supply_pool`` lists them, and ``supply_fill`` puts one on each site of the supply
strips that has room for it. A site has room when the apparent density there with the new particle
counted, rho_s = sum_j m_j W(x_s - x_j) + (walls) + m_ref W(0) (normalised as the predictor's), stays
within the rest density eps_s rho_f of the pores around it (eps_s the Shepard-interpolated porosity of
the water there; 1 where there is none), and no water particle lies within ``r_free``. The density test
is the one the predictor applies to every particle, so a refilled strip is as dense as the saturated bed
and no denser: the Shepard sum sum_j (m_j / rho_j) W, a partition of unity inside the water however
tightly it is packed, sees only its edge and lets the strips overfill. Both tests read the ISPH grid of the step
(positions at its start). A placed particle starts at rest with P = 0 and counts one more pass through
``supply_count``; its mass is unchanged. Fixed launch sequence, no host synchronisation: the step stays
graph-capturable.

The supplied level: ``level`` m above the floor, or with ``rise`` > 0 a level that climbs from the floor
at ``rise`` m/s from the start of each on-window up to ``level`` (sites above it wait). ``supply_gate``
shuts the floor outlet while the supply is on (``close_outlet``), as a supply through the breakage does,
and reopens it between on-windows; in the step it shuts, the outlet reads ``OUTLET_CLOSING`` so that
``guard.retire_and_check`` lets go what the floor plane would cut.
"""

import warp as wp

from warp_sphdem.kernels.solvers.coupling import solid_fraction
from warp_sphdem.kernels.guard import OUTLET_CLOSING, Boundary
from warp_sphdem.kernels.neighbors import Grid, grid_query, grid_query_next
from warp_sphdem.kernels.solvers.isph.kernel import bspline_w


@wp.struct
class SupplyParams:
    dt: float  # s, the SPH step (time = step counter x dt)
    start: float  # s
    period: float  # s, 0: continuous
    duration: float  # s, on-time within a period
    r_free: float  # m, a site with a water particle nearer than this is occupied
    fill_max: float  # largest density ratio rho_s / (eps_s rho_f) a placement may reach
    h: float  # m, kernel smoothing length
    density_scale: float  # lattice normalisation of the kernel sum (IsphSolver)
    wall_mass: float  # kg, a wall particle's clear-water mass rho_f d^3 (seen as eps rho_f d^3)
    rho_f: float  # kg/m^3
    m_ref: float  # kg, the typical mass of a placed particle
    n_fluid: int  # water particles in x_all before the wall particles
    level: float  # m above the floor, the highest sites' limit
    rise: float  # m/s, the supplied level's climb in each on-window; 0: level at once
    z_floor: float  # m, domain.lo[2]
    open_time: float  # s, domain.outlet.open_time
    close_outlet: int  # 1: the outlet is shut while the supply is on
    colours: int  # sites take turns: a site is tested in the steps where step % colours is its colour
    eps_from_soil: int  # 1: the site's porosity from the grains (site_porosity); 0: from the water there
    eps_min: float  # coupling.porosity_min


@wp.func
def supply_on(prm: SupplyParams, t: float):
    if t < prm.start:
        return False
    if prm.period > 0.0:
        return wp.mod(t - prm.start, prm.period) < prm.duration
    return True


@wp.func
def supply_level(prm: SupplyParams, t: float):
    """m above the floor up to which sites are filled at time t (s)."""
    if prm.rise <= 0.0:
        return prm.level
    t0 = prm.start
    if prm.period > 0.0:
        t0 = prm.start + wp.floor((t - prm.start) / prm.period) * prm.period
    return wp.min(prm.level, prm.rise * (t - t0))


@wp.func
def site_due(prm: SupplyParams, step: int, xs: wp.vec3, colour: int):
    """The site is tested in this step: its colour's turn, and under the supplied level."""
    if prm.colours > 1 and colour != step % prm.colours:
        return False
    return xs[2] - prm.z_floor <= supply_level(prm, float(step) * prm.dt)


@wp.kernel
def site_porosity(soil_grid: Grid, bnd: Boundary, xs: wp.array(dtype=wp.vec3), vs: wp.array(dtype=wp.vec3),
                  rs: wp.array(dtype=float), prm: SupplyParams, step: wp.array(dtype=wp.int32),
                  sites: wp.array(dtype=wp.vec3), colour: wp.array(dtype=wp.int32),
                  counters: wp.array(dtype=wp.int32), h: float, eps_site: wp.array(dtype=float)):
    """The porosity at the sites due this step, from the grains as the coupling computes it at a water
    particle (``coupling.porosity_at_fluid``): known in dry sand and in an empty cavity, where no water is."""
    s = wp.tid()
    if counters[0] == 0 or not site_due(prm, step[0], sites[s], colour[s]):
        return
    phi, vsum = solid_fraction(soil_grid, bnd, xs, vs, rs, sites[s], h)
    eps_site[s] = wp.clamp(1.0 - phi, prm.eps_min, 1.0)


@wp.kernel
def supply_gate(prm: SupplyParams, step: wp.array(dtype=wp.int32), outlet_open: wp.array(dtype=wp.int32)):
    """After ``guard.advance_counter``, before the retirement: the outlet shut while the supply is on. A
    function of the step number alone, so a resumed run gates as the uninterrupted one."""
    t = float(step[0]) * prm.dt
    if prm.close_outlet == 0 or t < prm.open_time:
        return
    if supply_on(prm, t):
        # closing only where it was open the step before (not where it opens into an on-window)
        if t - prm.dt >= prm.open_time and not supply_on(prm, t - prm.dt):
            outlet_open[0] = OUTLET_CLOSING
        else:
            outlet_open[0] = 0
    else:
        outlet_open[0] = 1


@wp.kernel
def supply_reset(counters: wp.array(dtype=wp.int32)):
    """counters[0]: retired water particles listed; [1]: sites that claimed one."""
    counters[0] = 0
    counters[1] = 0


@wp.kernel
def supply_pool(prm: SupplyParams, step: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                pool: wp.array(dtype=wp.int32), counters: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if active[i] != 0 or not supply_on(prm, float(step[0]) * prm.dt):
        return
    k = wp.atomic_add(counters, 0, 1)
    pool[k] = i


@wp.func
def site_has_room(g: Grid, prm: SupplyParams, xs: wp.vec3, eps_site_s: float, x_all: wp.array(dtype=wp.vec3),
                  active: wp.array(dtype=wp.int32), mass: wp.array(dtype=float), density: wp.array(dtype=float),
                  porosity: wp.array(dtype=float)):
    """Whether a site at ``xs`` takes a particle: no water within ``r_free`` and the apparent density with
    the particle counted within ``fill_max`` eps_s rho_f."""
    r_free2 = prm.r_free * prm.r_free
    rho_w = float(0.0)  # sum m_j W over the water
    vol = float(0.0)  # sum (m_j / rho_j) W: Shepard weights for the porosity there
    eps_vol = float(0.0)
    wall_w = float(0.0)  # sum W over the wall particles
    q = grid_query(g, xs)
    while True:
        q = grid_query_next(g, q)
        j = q.index
        if j < 0:
            break
        d = x_all[j] - xs
        r2 = wp.dot(d, d)
        w = bspline_w(wp.sqrt(r2), prm.h)
        if j < prm.n_fluid:
            if active[j] != 0:
                if r2 < r_free2:
                    return False
                rho_w += mass[j] * w
                vj = mass[j] / wp.max(density[j], 1.0e-6) * w
                vol += vj
                eps_vol += vj * porosity[j]
        else:
            wall_w += w
    eps_s = float(1.0)
    if prm.eps_from_soil != 0:
        eps_s = eps_site_s
    elif vol > 1.0e-3:
        eps_s = eps_vol / vol
    rho_s = (rho_w + prm.wall_mass * eps_s * wall_w + prm.m_ref * bspline_w(0.0, prm.h)) * prm.density_scale
    return rho_s <= prm.fill_max * eps_s * prm.rho_f


@wp.func
def place(j: int, xs: wp.vec3, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
          pressure: wp.array(dtype=float), active: wp.array(dtype=wp.int32), supply_count: wp.array(dtype=wp.int32)):
    """Particle j put at rest on the site ``xs`` with P = 0, one more pass counted."""
    x[j] = xs
    v[j] = wp.vec3(0.0, 0.0, 0.0)
    pressure[j] = 0.0
    active[j] = 1
    supply_count[j] = supply_count[j] + 1


@wp.kernel
def supply_fill(
    g: Grid,
    prm: SupplyParams,
    step: wp.array(dtype=wp.int32),
    sites: wp.array(dtype=wp.vec3),
    colour: wp.array(dtype=wp.int32),
    eps_site: wp.array(dtype=float),
    x_all: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    mass: wp.array(dtype=float),
    density: wp.array(dtype=float),
    porosity: wp.array(dtype=float),
    pool: wp.array(dtype=wp.int32),
    counters: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    pressure: wp.array(dtype=float),
    supply_count: wp.array(dtype=wp.int32),
):
    s = wp.tid()
    if counters[0] == 0:  # nothing to place, or the schedule is off (supply_pool then lists nothing)
        return
    xs = sites[s]
    if not site_due(prm, step[0], xs, colour[s]):
        return
    if not site_has_room(g, prm, xs, eps_site[s], x_all, active, mass, density, porosity):
        return
    k = wp.atomic_add(counters, 1, 1)
    if k >= counters[0]:
        return
    place(pool[k], xs, x, v, pressure, active, supply_count)
