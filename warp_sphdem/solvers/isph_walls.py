"""Wall/dummy particles of the water solver: fixed particles on the water's lattice outside the box.

Every solid face of the box (a face not open in the model's boundary) gets ``WALL_LAYERS`` layers of wall
particles, kept out of the water ``Particles``. They complete the kernel support (density, no false free
surface), are at rest for viscosity (no-slip) and carry the pressure of the PPE's wall condition
(``kernels.solvers.isph.ppe``). The floor outlet (``domain.outlet``) has no wall particles, so water falls
through and ``kernels/guard.py`` retires it; while the outlet is shut (before ``domain.outlet.open_time``,
or by the groundwater supply's ``close_outlet``) an outlet cover of the same lattice closes the opening
for the water as the DEM floor closes it for the grains.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["WALL_LAYERS", "wall_particles", "boundary_particles"]

WALL_LAYERS = 3  # 3 d > 2.4 d: a full support even for water pressed 0.5 d into the wall layer


def wall_particles(model, d: float, layers: int = WALL_LAYERS, *, outlet_cover: bool = False):
    """Positions and outward normals (numpy float32) of the wall/dummy particles of ``model``'s box.

    Each axis gets the lattice lo + (i + 1/2) d inside the box and ``layers`` layers beyond every face;
    a point is a wall particle when it lies beyond at least one solid face and beyond no open face (bit f
    of ``model.boundary.open_faces``, faces x-, x+, y-, y+, z-, z+), and is not under the floor outlet.
    The normal (pointing out of the water) is the normalised sum of the normals of the faces it lies
    beyond. ``outlet_cover=True`` returns instead the wall particles under the floor opening that the
    plain call leaves out.
    """
    dom = model.scene.domain
    open_faces = int(model.boundary.open_faces)
    lo = np.asarray(dom.lo, dtype=np.float64)
    hi = np.asarray(dom.hi, dtype=np.float64)
    axes = []
    for a in range(3):
        inner = lo[a] + (np.arange(int(math.floor((hi[a] - lo[a]) / d + 1e-9))) + 0.5) * d
        below = lo[a] - (np.arange(layers)[::-1] + 0.5) * d
        above = hi[a] + (np.arange(layers) + 0.5) * d
        axes.append(np.concatenate([below, inner, above]))
    g = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([c.ravel() for c in g], axis=1)
    wall = np.zeros(len(pts), dtype=bool)
    blocked = np.zeros(len(pts), dtype=bool)
    normal = np.zeros_like(pts)
    for f in range(6):
        a, upper = f // 2, f % 2 == 1
        beyond = pts[:, a] > hi[a] if upper else pts[:, a] < lo[a]
        if (open_faces >> f) & 1:
            blocked |= beyond
        else:
            wall |= beyond
            normal[beyond, a] += 1.0 if upper else -1.0
    keep = wall & ~blocked
    under = np.zeros(len(pts), dtype=bool)
    o = dom.outlet
    if o.shape == "rect":
        c, s = o.center, o.size
        under = (pts[:, 0] > c[0] - 0.5 * s[0]) & (pts[:, 0] < c[0] + 0.5 * s[0]) & \
                (pts[:, 1] > c[1] - 0.5 * s[1]) & (pts[:, 1] < c[1] + 0.5 * s[1]) & (pts[:, 2] < lo[2])
    keep &= under if outlet_cover else ~under
    pts, normal = pts[keep], normal[keep]
    nn = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = normal / np.maximum(nn, 1e-30)
    return pts.astype(np.float32), normal.astype(np.float32)


def boundary_particles(model, d: float, n_fluid: int):
    """Every fixed particle of the water solver: positions and normals (the walls, then the outlet cover
    where the outlet can be shut) and the cover's [start, end) in the packed arrays, whose first
    ``n_fluid`` rows are the water."""
    dom = model.scene.domain
    xw, nw = wall_particles(model, d)
    cover = (0, 0)
    # shut until open_time, or by the supply while it runs (close_outlet is valid only with a supply on)
    if dom.outlet.shape == "rect" and (dom.outlet.open_time > 0.0 or model.scene.water.supply.close_outlet):
        xc, nc = wall_particles(model, d, outlet_cover=True)
        cover = (n_fluid + len(xw), n_fluid + len(xw) + len(xc))
        xw, nw = np.concatenate([xw, xc]), np.concatenate([nw, nc])
    return xw, nw, cover
