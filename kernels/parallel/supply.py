"""The groundwater supply across ranks (device code of ``warp_sphdem.parallel.supply``).

The one-rank kernel (``kernels.solvers.supply.supply_fill``) tests a site and claims a particle of the
pool in one pass. Across ranks the two come apart: each rank tests the sites of its own slab
(:func:`site_room`), the host matches the sites that have room with the pool of every rank in the order
one rank's pass takes them, and each rank places the particles matched to its sites (:func:`place_at`).
"""

import warp as wp

from warp_sphdem.kernels.neighbors import Grid
from warp_sphdem.kernels.solvers.supply import SupplyParams, place, site_due, site_has_room

wp.set_module_options({"enable_backward": False})


@wp.kernel
def site_room(g: Grid, prm: SupplyParams, step: wp.array(dtype=wp.int32), sites: wp.array(dtype=wp.vec3),
              colour: wp.array(dtype=wp.int32), eps_site: wp.array(dtype=float), mine: wp.array(dtype=wp.int32),
              x_all: wp.array(dtype=wp.vec3), active: wp.array(dtype=wp.int32), mass: wp.array(dtype=float),
              density: wp.array(dtype=float), porosity: wp.array(dtype=float), room: wp.array(dtype=wp.int32)):
    """room[s] = 1 where site s lies in this rank's slab (``mine``), is due this step and takes a particle."""
    s = wp.tid()
    room[s] = 0
    if mine[s] == 0:
        return
    xs = sites[s]
    if not site_due(prm, step[0], xs, colour[s]):
        return
    if site_has_room(g, prm, xs, eps_site[s], x_all, active, mass, density, porosity):
        room[s] = 1


@wp.kernel
def place_at(ids: wp.array(dtype=wp.int32), site_of: wp.array(dtype=wp.int32), sites: wp.array(dtype=wp.vec3),
             x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), pressure: wp.array(dtype=float),
             active: wp.array(dtype=wp.int32), supply_count: wp.array(dtype=wp.int32)):
    """Particle ids[k] placed on site site_of[k]."""
    k = wp.tid()
    place(ids[k], sites[site_of[k]], x, v, pressure, active, supply_count)
