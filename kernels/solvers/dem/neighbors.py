"""DEM Verlet neighbour list with a skin (device code): the candidate partners of each particle and the
per-pair contact history stored in the list entries (Verlet 1967, Phys. Rev. 159:98; the GPU DEM layout of
e.g. Govender et al. 2016, Comput. Phys. Commun. 207:1, with history kept per entry).

Layout. The list is built in the cell order of the neighbour grid: particle ``order[t]`` owns position t,
``rank[i]`` is the position of particle i, and entry s of position t sits at ``s * stride + t``, so the
threads of a warp (consecutive t, neighbouring particles) read consecutive words. ``count[t]`` entries
are valid. Each entry packs the partner index j and the pair state into one int32, ``4 j + state``
(state 0: candidate without history, ``SLOT_BRIDGE`` 1, ``SLOT_CONTACT`` 2 as in
:mod:`~warp_sphdem.kernels.solvers.dem.contact`), so a contact thread loads one word per candidate; j < 2^29.
Beside it: the tangential spring ``xi`` (m, meaningful only in state 2) and, with cohesion, the toroid
cache (``bvol`` m^3, ``bforce`` N). The contact kernel updates them in place.

Candidates (the pairs the contact kernel must see until the next build): j with
``|x_j - x_i| < r_i + r_j + skin`` (every pair that can touch before any particle moves half a skin),
plus the pairs that hold a liquid bridge now (state 1 or 2) up to ``r_i + r_j + bridge_search + skin``.
A bridge forms only at contact, so a separated pair without one never needs to be listed however close
it is; that keeps wet lists nearly as short as dry ones.

Rebuild. ``x_build`` holds each particle's position at the build (``FAR`` for a particle that was not
listed: retired). ``displacement_check`` raises ``flag[0]`` when a particle has moved more than half the
skin, so no pair can have closed in by more than the skin, or when a particle retired or came back; the
host runs the build under ``wp.capture_if(flag)``. :func:`build_list` writes the new list into the spare
buffers, carrying each pair's history over by partner id from the old list (a linear search over the
particle's old entries); the host copies it back into the primary buffers, so the
buffers the contact kernel sees never change and a CUDA graph can replay any number of steps.
"""

import warp as wp

# forward only (halves compile time); max_unroll 1 as in kernels.neighbors
wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from warp_sphdem.kernels.neighbors import Grid, grid_query, grid_query_next

FAR = wp.constant(1.0e30)  # m, x_build of a particle outside the list
FAR_TEST = wp.constant(1.0e29)


@wp.func
def entry_pack(j: int, state: int):
    """One list word from the partner index j >= 0 and the pair state 0..3."""
    return j * 4 + state


@wp.func
def entry_partner(e: int):
    return e >> 2


@wp.func
def entry_state(e: int):
    return e & 3


@wp.func
def list_stale(active: int, x: wp.vec3, x_build: wp.vec3, half_skin2: float):
    """Whether a particle's list entries are out of date: a live one has moved more than half the skin since
    the build (an unlisted one, at FAR, overflows to inf: also a rebuild), a retired one is still listed."""
    if active != 0:
        d = x - x_build
        return wp.dot(d, d) > half_skin2
    return x_build[0] < FAR_TEST


@wp.kernel
def displacement_check(
    x: wp.array(dtype=wp.vec3),
    active: wp.array(dtype=wp.int32),
    x_build: wp.array(dtype=wp.vec3),
    half_skin2: float,  # m^2, (skin / 2)^2
    flag: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    if list_stale(active[i], x[i], x_build[i], half_skin2):
        flag[0] = 1


@wp.kernel
def build_list(
    grid: Grid,
    x: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32),
    fixed: wp.array(dtype=wp.int32),
    skin: float,  # m
    bridge_search: float,  # m, largest rupture distance (0 when dry)
    capacity: int,
    stride: int,
    cohesion: int,
    rank: wp.array(dtype=wp.int32),  # in: position at the last build, out: position now
    count_old: wp.array(dtype=wp.int32),
    entry_old: wp.array(dtype=wp.int32),
    xi_old: wp.array(dtype=wp.vec3),
    bvol_old: wp.array(dtype=float),
    bforce_old: wp.array(dtype=float),
    order: wp.array(dtype=wp.int32),
    count_new: wp.array(dtype=wp.int32),
    entry_new: wp.array(dtype=wp.int32),
    xi_new: wp.array(dtype=wp.vec3),
    bvol_new: wp.array(dtype=float),
    bforce_new: wp.array(dtype=float),
    x_build: wp.array(dtype=wp.vec3),
    warn_count: int,
    overflow: wp.array(dtype=wp.int32),
):
    t = wp.tid()
    i = grid.sorted_ids[t]
    order[t] = i
    t_old = rank[i]  # only this thread touches rank[i]: safe in place
    rank[i] = t
    n_old = count_old[t_old]
    xi_ = x[i]
    if active[i] == 0:
        x_build[i] = wp.vec3(FAR)
        count_new[t] = 0
        return
    x_build[i] = xi_
    if fixed[i] != 0:  # an immovable particle keeps no history: its partners hold the pair
        count_new[t] = 0
        return
    ri = radius[i]
    cnt = int(0)
    q = grid_query(grid, xi_)
    while True:
        q = grid_query_next(grid, q)
        j = q.index
        if j < 0:
            break
        if j == i:
            continue
        d = x[j] - xi_
        dist2 = wp.dot(d, d)
        touch = ri + radius[j] + skin
        reach = touch + bridge_search
        if dist2 >= reach * reach:
            continue
        near = dist2 < touch * touch
        if not near and cohesion == 0:
            continue
        e = entry_pack(j, 0)
        xi = wp.vec3(0.0)
        bv = float(0.0)
        bf = float(0.0)
        for s in range(n_old):
            ko = s * stride + t_old
            eo = entry_old[ko]
            if entry_partner(eo) == j:
                e = eo
                if entry_state(eo) != 0:
                    xi = xi_old[ko]
                    if cohesion != 0:
                        bv = bvol_old[ko]
                        bf = bforce_old[ko]
                break
        if not near and entry_state(e) == 0:
            continue  # apart and without a bridge: cannot matter before the next build
        if cnt < capacity:
            kn = cnt * stride + t
            entry_new[kn] = e
            xi_new[kn] = xi
            if cohesion != 0:
                bvol_new[kn] = bv
                bforce_new[kn] = bf
        cnt += 1
    count_new[t] = wp.min(cnt, capacity)
    # overflow = [1 once a list overflowed, the longest list from warn_count up]: the run's near-capacity
    # warning sees the peak of every build, not only the lists standing at an output frame
    if cnt >= warn_count:
        wp.atomic_max(overflow, 1, cnt)
    if cnt > capacity:
        wp.atomic_max(overflow, 0, 1)


@wp.kernel
def cell_ranges(keys: wp.array(dtype=wp.int32), n: int, cell_start: wp.array(dtype=wp.int32),
                cell_end: wp.array(dtype=wp.int32)):
    """Cell ranges of the grid from its sorted keys by binary search, one thread per cell: the same
    ``cell_start``/``cell_end`` as the histogram and scan of :class:`~warp_sphdem.neighbors.NeighborGrid` (empty
    cells included, rows contiguous), without the scan's temporary allocation, which a conditional
    CUDA graph body cannot hold."""
    c = wp.tid()
    lo = int(0)
    hi = n
    while lo < hi:  # first slot with key >= c
        mid = (lo + hi) // 2
        if keys[mid] < c:
            lo = mid + 1
        else:
            hi = mid
    s = lo
    hi = n
    while lo < hi:  # first slot with key >= c + 1
        mid = (lo + hi) // 2
        if keys[mid] <= c:
            lo = mid + 1
        else:
            hi = mid
    cell_start[c] = s
    cell_end[c] = lo
