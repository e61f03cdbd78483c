"""DEM soil solver (paper section 3.4-3.6): host orchestration of :mod:`kernels.dem_contact` and
:mod:`kernels.dem_integrate`.

One step (device work only, fixed launch sequence, no allocation, no host synchronisation): test whether
any particle has moved more than half the skin since the last list build (a device flag: a pass of its own
on the first sub-step of an outer step, otherwise set by the previous step's integrator), rebuild the
Verlet neighbour list under ``wp.capture_if(flag)`` (grid build, candidate search carrying the pair
history over, copy back into the primary buffers: :mod:`kernels.dem_neighbors`), gather the contact
forces of each particle from its list entries (history updated in place), integrate, swap the two bridge
count buffers. The bridge counts swap every step, so a CUDA graph should capture an even number of steps;
the list itself always lives in the same buffers. The list overflow flag is read on the host by
:meth:`DemSolver.check` (called at guard checks) and :meth:`stats`, which raise :class:`ContactOverflow`.

Neighbour list. Candidates are the pairs closer than r_i + r_j + skin, plus the pairs holding a liquid
bridge (up to r_i + r_j + s_max + skin); ``soil.contact_capacity`` entries per particle (default 32; a
dense dry packing lists about 6-12, a wet one a few more, one per bridge between separated grains).
``soil.neighbor_skin`` (fraction of d, default 0.15) trades list length against rebuild frequency
(measured in ``bench/NOTES.md``). Memory: (16 B, + 8 B wet) x capacity x 2 (the spare list of the build)
per particle, plus 12 B per wall.

Time step. For a linear spring k between masses with effective mass m_eff the contact lasts
t_c = pi sqrt(m_eff / k) (undamped); we take the smallest pair mass (two of the lightest particles,
m_eff = m_min / 2) and the stiffer of the normal and tangential springs. ``dt_suggested = t_c / N`` with
N = ``time.dem_steps_per_contact`` (default 20). ``dt_limit = t_c / 5``: symplectic Euler on one undamped
linear contact is stable for omega dt < 2, i.e. dt < 0.64 t_c, but a particle squeezed between several
contacts feels a stiffer effective spring (about twice as stiff for a particle in a column, omega up by
sqrt(2)) and the dashpot shrinks the stable range, while the contact itself is only resolved by a handful of
steps; t_c / 5 keeps a factor of about 2 from the single-contact bound and still samples a contact with 5
steps. The restitution error of a resolved contact is first order in dt (about 1 % at N = 500 for
e = 0.1, a few % at N = 20): scenes that measure e should raise N.

Cohesion (``modules.cohesion``, paper section 3.6, eq. 29): liquid bridges between particle pairs with
their life cycle in the contact slots (see :mod:`kernels.dem_contact`). The bridge count of each particle
(``nbridge``, double buffered) is the number of bridges it kept in the previous step; it shares the
particle's water among its bridges. Per-pair bridge state lives in the list entries and, with the counts, is part of :meth:`DemSolver.state_arrays`, so a checkpoint continues a
wet run bitwise. The largest bridge is that of two r_max particles with one bridge each, V_max =
w (rho_s / rho_w) (4/3) pi r_max^3; its rupture distance s_max bounds every bridge, and the neighbour
grid's cell (2 r_max + s_max + skin, plus 5 % of r_max for round-off) makes the list build see every pair
that can hold one. Walls hold no bridges (documented in the kernel module).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warp_sphdem.solvers import cohesion as _coh
from warp_sphdem.scene.config import SceneError
from warp_sphdem.neighbors import NeighborGrid
from warp_sphdem.kernels.solvers.dem import contact as dc
from warp_sphdem.kernels.solvers.dem import integrate as di
from warp_sphdem.kernels.solvers.dem import neighbors as dn
from warp_sphdem.kernels import neighbors as nk
from warp_sphdem.solvers.base import Solver
from warp_sphdem.state import Particles

# contact kernel variant: None picks the table-only bridge force where the scene's bridges all lie inside
# the bridge table (warp_sphdem.solvers.cohesion.table_covers), True / False force it (benchmarks); fast_math for
# the benchmark's comparison only
CONTACT_TABLE_ONLY = None
CONTACT_FAST_MATH = False

__all__ = ["DemSolver", "ContactOverflow"]


class ContactOverflow(SceneError):
    """A particle had more neighbour-list candidates than ``soil.contact_capacity`` entries."""


def live_slots(counts: np.ndarray, capacity: int) -> np.ndarray:
    """(capacity, stride) mask of the list slots that hold an entry: slot s of list position t sits at
    s * stride + t (kernels.dem_neighbors) and is live for s < counts[t]; later slots keep whatever an earlier
    list left there (host)."""
    return np.arange(capacity)[:, None] < np.asarray(counts)[None, :]


def _ln_e(e: float, key: str) -> float:
    if not (0.0 < e <= 1.0):
        raise SceneError(f"{key}: {e:g} is out of range; allowed: 0 < e <= 1 (or -1 for the soil's)")
    return math.log(e)


class DemSolver(Solver):
    """Spring-dashpot DEM with tangential history, rotation, rolling friction and walls for one phase."""

    rotation = True  # False freezes rotation (a sliding block instead of a sphere); validation only

    def __init__(self, model, state, control):
        self.p = p = Particles(model.soil, state.soil)
        self.scene = sc = model.scene
        self.gravity = model.gravity
        self.boundary = model.boundary
        soil, dom, mods = sc.soil, sc.domain, sc.modules
        dev = p.device
        self.device = dev
        n = max(p.count, 1)
        C = int(soil.contact_capacity)
        self.capacity = C

        self.omega = p.fields["omega"]
        e_wall = dom.wall_restitution if dom.wall_restitution >= 0.0 else soil.restitution
        if 0.0 <= dom.wall_restitution < 0.01:
            raise SceneError(f"{sc.scene.name}: domain.wall_restitution: {dom.wall_restitution:g} is out of range; "
                             f"allowed: -1 (the soil's) or 0.01 .. 1")
        self.e_wall = float(e_wall)

        r = p.radius.numpy()[: p.count] if p.count else np.array([0.5 * soil.diameter], np.float32)
        m = p.mass.numpy()[: p.count] if p.count else np.array([soil.density * math.pi / 6 * soil.diameter ** 3])
        self.r_max = float(r.max())
        self.m_min = float(m.min())

        # largest possible bridge: two particles of r_max with a single bridge each (the sharing rule of
        # kernels.cohesion.bridge_volume_from_water at n = 1)
        vol_max = 0.0
        if mods.cohesion:
            vol_max = soil.water_content * (soil.density / sc.water.density) * (4.0 / 3.0) * math.pi * self.r_max ** 3
        self.bridge_volume_max = float(vol_max)
        out = wp.zeros(1, dtype=float, device=dev)
        wp.launch(dc.max_rupture_distance, dim=1, inputs=[float(vol_max), float(soil.contact_angle), out], device=dev)
        self.bridge_search = float(out.numpy()[0]) if mods.cohesion else 0.0

        cp = dc.ContactParams()
        cp.k_n = float(soil.stiffness)
        cp.kt_ratio = float(soil.tangential_stiffness_ratio)
        cp.ln_e = _ln_e(soil.restitution, "soil.restitution")
        cp.ln_e_wall = _ln_e(self.e_wall, "domain.wall_restitution")
        cp.mu = float(soil.friction)
        cp.mu_wall = float(dom.wall_friction)
        cp.rolling = float(soil.rolling_friction) if mods.rolling_friction else 0.0
        cp.capacity = C
        cp.cohesion = 1 if mods.cohesion else 0
        cp.kappa = float(soil.kappa_effective)
        cp.water_content = float(soil.water_content)
        cp.density_ratio = float(soil.density / sc.water.density)
        cp.contact_angle = float(soil.contact_angle)
        cp.surface_tension = float(soil.surface_tension)
        cp.saturated_factor = float(soil.saturated_cohesion_factor)
        cp.bridge_search = float(self.bridge_search)
        self.params = cp
        # the toroid force tabulated once for the scene's contact angle and radius ratios (kernels.cohesion)
        r_min = float(r.min())
        self.bridge_table = (_coh.bridge_table(soil.contact_angle, self.r_max / r_min, device=dev)
                             if mods.cohesion else _coh.empty_bridge_table(dev))
        table_only = CONTACT_TABLE_ONLY
        if table_only is None:
            table_only = not mods.cohesion or _coh.table_covers(self.bridge_table, soil.water_content,
                                                                 cp.density_ratio, self.r_max / r_min, C)
        self.contact_kernel = dc.contact_forces_kernel(table_only=table_only, fast_math=CONTACT_FAST_MATH)

        cyl = dom.cylinders
        a = [[c.center[0], c.center[1], c.radius, c.friction] for c in cyl] or [[0.0, 0.0, 1.0, 0.0]]
        b = [[c.base, c.height, c.lift_start, c.lift_speed] for c in cyl] or [[0.0, 0.0, 0.0, 0.0]]
        self.cyl_a = wp.array(np.asarray(a, np.float32), dtype=wp.vec4, device=dev)
        self.cyl_b = wp.array(np.asarray(b, np.float32), dtype=wp.vec4, device=dev)
        self.n_cyl = len(cyl)

        if self.n_cyl > 32 - dc.WALL_FACES:
            raise SceneError(f"{sc.scene.name}: domain.cylinders: {self.n_cyl} walls; allowed: at most "
                             f"{32 - dc.WALL_FACES} with DEM")
        skin_frac = float(getattr(soil, "neighbor_skin", 0.15))
        self.skin = skin_frac * float(soil.diameter)

        # Verlet list (kernels.dem_neighbors): primary buffers (history updated in place) and the spare
        # buffers the build writes before copying back
        self.stride = n
        self.order = wp.array(np.arange(n, dtype=np.int32), device=dev)
        self.rank = wp.array(np.arange(n, dtype=np.int32), device=dev)
        self.count = [wp.zeros(n, dtype=wp.int32, device=dev) for _ in range(2)]
        self.entry = [wp.zeros(n * C, dtype=wp.int32, device=dev) for _ in range(2)]
        self.xi_h = [wp.zeros(n * C, dtype=wp.vec3, device=dev) for _ in range(2)]
        # per-entry cache of the toroid solve (kernels.dem_contact); a size-1 dummy when dry
        nb = n * C if mods.cohesion else 1
        self.bvol = [wp.zeros(nb, dtype=float, device=dev) for _ in range(2)]
        self.bforce = [wp.zeros(nb, dtype=float, device=dev) for _ in range(2)]
        # positions at the last build; FAR everywhere makes the first step build
        self.x_build = wp.full(n, wp.vec3(1.0e30, 1.0e30, 1.0e30), dtype=wp.vec3, device=dev)
        self.rebuild_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        # threads per block of the per-step kernels (None: Warp's 256); tools/bench.py times others
        self.block_dim = None
        self.rebuilds = 0  # host count of builds run outside a graph (diagnostics)
        n_wall = dc.WALL_FACES + self.n_cyl
        self.wall_mask = wp.zeros(n, dtype=wp.int32, device=dev)
        self.wall_xi = wp.zeros(n * n_wall, dtype=wp.vec3, device=dev)
        self.n_wall = n_wall
        self.nbridge = [wp.zeros(n, dtype=wp.int32, device=dev) for _ in range(2)]
        self.cur = 0
        self.force = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.torque = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.roll = wp.zeros(n, dtype=float, device=dev)
        # fluid forces set by the coupling (zero in dry scenes), N
        self.external_force = p.fields["external_force"]
        self.overflow = wp.zeros(2, dtype=wp.int32, device=dev)
        self.time = wp.zeros(1, dtype=wp.float64, device=dev)

        self.cell_size = 2.0 * self.r_max + self.bridge_search + self.skin + 0.05 * self.r_max
        self.grid = NeighborGrid(dom.lo, dom.hi, self.cell_size, n, device=dev)
        self._checked_step = -1

    # ---- time step ------------------------------------------------------------------------------------
    def contact_time(self) -> float:
        """t_c = pi sqrt(m_eff / k) in s for the lightest pair and the stiffer spring."""
        soil = self.scene.soil
        k = soil.stiffness * max(1.0, soil.tangential_stiffness_ratio)
        return math.pi * math.sqrt(0.5 * self.m_min / k)

    def dt_suggested(self) -> float:
        return self.contact_time() / self.scene.time.dem_steps_per_contact

    def dt_limit(self) -> float:
        return self.contact_time() / 5.0

    def limit_reason(self) -> str:
        return f"contact time t_c = {self.contact_time():.4g} s, dt <= t_c / 5"

    # ---- step -------------------------------------------------------------------------------------------
    def step(self, dt: float, full_check: bool = True):
        """One DEM step of ``dt`` s (device work only).

        ``full_check``: test every particle against its position at the last list build before the
        step (needed when positions or ``active`` may have changed outside this solver: the first
        sub-step of an outer step, after the guard retired particles, after a load). Otherwise the
        test made by the previous step's integration decides (the same positions, so the same answer).
        """
        p = self.p
        if p.count == 0:
            return
        o, nw = self.cur, 1 - self.cur
        half_skin2 = float((0.5 * self.skin) ** 2)
        if full_check:
            self.rebuild_flag.zero_()
            wp.launch(dn.displacement_check, dim=p.count,
                      inputs=[p.x, p.active, self.x_build, half_skin2, self.rebuild_flag],
                      device=self.device)
        wp.capture_if(self.rebuild_flag, on_true=self._build_list)
        wp.launch(self.contact_kernel, dim=p.count,
                  inputs=[self.boundary, self.params, self.bridge_table, self.order, self.count[0], self.entry[0], self.xi_h[0],
                          self.bvol[0], self.bforce[0], self.stride, self.wall_mask, self.wall_xi,
                          p.x, p.v, self.omega, p.radius, p.mass, p.active, p.fixed, p.saturation,
                          self.cyl_a, self.cyl_b, self.n_cyl, self.time, float(dt),
                          self.nbridge[o], self.nbridge[nw], self.force, self.torque, self.roll],
                  device=self.device, block_dim=self.block_dim)
        wp.launch(di.integrate, dim=p.count,
                  inputs=[p.x, p.v, self.omega, p.radius, p.mass, p.active, p.fixed, self.force, self.torque,
                          self.roll, self.external_force, self.gravity, 1 if self.rotation else 0, float(dt),
                          self.time, self.x_build, half_skin2, self.rebuild_flag],
                  device=self.device, block_dim=self.block_dim)
        self.cur = nw

    def substeps(self, dt: float, n: int):
        """``n`` DEM steps of ``dt / n`` s: one outer step's sub-steps. Only the first tests every particle
        against the list build; the others take the test from the previous sub-step's integrator."""
        for k in range(n):
            self.step(dt / n, full_check=(k == 0))

    def _build_list(self):
        """Rebuild the Verlet list (device work only; run under ``wp.capture_if``)."""
        p = self.p
        self.rebuilds += 1
        # NeighborGrid.build without its scan (a scan allocates temporaries, which a conditional CUDA
        # graph body cannot hold): the radix sort, then the cell ranges by binary search
        g = self.grid
        wp.launch(nk.assign_cells, dim=p.count, inputs=[g.view, p.x, p.active, g.cell_count, g.keys, g.values],
                  device=self.device)
        wp.utils.radix_sort_pairs(g.keys, g.values, p.count)
        wp.launch(dn.cell_ranges, dim=g.cell_count, inputs=[g.keys, p.count, g.cell_start, g.cell_end],
                  device=self.device)
        cp = self.params
        wp.launch(dn.build_list, dim=p.count,
                  inputs=[self.grid.view, p.x, p.radius, p.active, p.fixed, float(self.skin), float(cp.bridge_search),
                          self.capacity, self.stride, cp.cohesion, self.rank,
                          self.count[0], self.entry[0], self.xi_h[0], self.bvol[0], self.bforce[0],
                          self.order, self.count[1], self.entry[1], self.xi_h[1], self.bvol[1], self.bforce[1],
                          self.x_build, self.overflow],
                  device=self.device)
        for a in (self.count, self.entry, self.xi_h, self.bvol, self.bforce):
            wp.copy(a[0], a[1])
        # fresh list: the sub-steps that follow without a full check test against the new x_build
        self.rebuild_flag.zero_()

    # ---- host side --------------------------------------------------------------------------------------
    def check(self, step: int):
        """Raise :class:`ContactOverflow` if a list build found more candidates than entries (host sync)."""
        ov = self.overflow.numpy()
        if ov[0]:
            C = self.capacity
            raise ContactOverflow(
                f"{self.scene.scene.name}: soil.contact_capacity: {C} neighbour-list entries overflowed "
                f"(a particle had {int(ov[1])} candidate partners within r_i + r_j + skin, or bridges, by step "
                f"{step}); allowed: 4 .. 64, set at least {int(ov[1])}")

    def slots(self):
        """Host view of the history in the old per-particle slot form (tests, energy, statistics): arrays
        (count, capacity + walls) of partner (j >= 0, ``WALL_PARTNER0 - f`` for face f, ``CYL_PARTNER0 - c``
        for cylinder c, -1 empty; compact: the list entries in state != 0 in list order, then the walls
        touched last step), ``xi`` (m) and state."""
        n, C, W = self.p.count, self.capacity, self.n_wall
        S = C + W
        part = np.full((n, S), -1, np.int32)
        xi = np.zeros((n, S, 3), np.float32)
        flag = np.zeros((n, S), np.int32)
        if n == 0:
            return part, xi, flag
        N = self.stride
        rank = self.rank.numpy()[:n]
        cnt = self.count[0].numpy()[rank]
        ent = self.entry[0].numpy().reshape(C, N)[:, rank].T  # (n, C)
        exi = self.xi_h[0].numpy().reshape(C, N, 3)[:, rank].transpose(1, 0, 2)
        mask = self.wall_mask.numpy()[:n]
        wxi = self.wall_xi.numpy().reshape(W, N, 3)[:, :n].transpose(1, 0, 2)
        for i in range(n):
            k = 0
            for s_ in range(int(cnt[i])):
                st = int(ent[i, s_]) & 3
                if st:
                    part[i, k], flag[i, k] = int(ent[i, s_]) >> 2, st
                    if st == dc.SLOT_CONTACT:
                        xi[i, k] = exi[i, s_]
                    k += 1
            for w in range(W):
                if (int(mask[i]) >> w) & 1:
                    part[i, k] = dc.WALL_PARTNER0 - w if w < dc.WALL_FACES else dc.CYL_PARTNER0 - (w - dc.WALL_FACES)
                    xi[i, k] = wxi[i, w]
                    flag[i, k] = dc.SLOT_CONTACT
                    k += 1
        return part, xi, flag

    def _slot_view(self, which: int):
        a = self.slots()[which]
        v = wp.array(a.reshape(-1, 3) if a.ndim == 3 else a.reshape(-1), dtype=wp.vec3 if a.ndim == 3 else wp.int32,
                     device=self.device)
        return [v, v]  # indexable by ``cur`` like the old double buffers

    partner = property(lambda self: self._slot_view(0), doc="old-style slot partners (host view, tests)")
    xi = property(lambda self: self._slot_view(1), doc="old-style slot springs in m (host view, tests)")
    flag = property(lambda self: self._slot_view(2), doc="old-style slot states (host view, tests)")

    def _entry_states(self) -> np.ndarray:
        """(count, capacity) pair states of the list entries, 0 past each particle's list (host)."""
        n, C = self.p.count, self.capacity
        st = self.entry[0].numpy().reshape(C, self.stride) & 3
        st[~live_slots(self.count[0].numpy(), C)] = 0
        return st[:, self.rank.numpy()[:n]].T

    def contact_counts(self) -> np.ndarray:
        """Pairs with history (contacts and bridges) plus walls touched, per particle (host)."""
        mask = self.wall_mask.numpy()[: self.p.count]
        walls = sum(((mask >> w) & 1) for w in range(self.n_wall))
        return (self._entry_states() != 0).sum(axis=1) + walls

    def list_lengths(self) -> np.ndarray:
        """Neighbour-list candidates per particle (host)."""
        return self.count[0].numpy()[self.rank.numpy()[: self.p.count]]

    def list_fill(self) -> tuple[int, int]:
        """(longest neighbour list now, ``soil.contact_capacity``): the run's near-capacity warning (host)."""
        return (int(self.list_lengths().max()) if self.p.count else 0), self.capacity

    def stats(self) -> dict:
        # no check() here: the summary of a run stopped by an overflow reads these statistics too
        p = self.p
        if p.count == 0:
            return {}
        cnt = self.contact_counts()
        live = p.active.numpy()[: p.count] != 0
        w = self.omega.numpy()[: p.count]
        out = {
            "contacts_mean": float(cnt[live].mean()) if live.any() else 0.0,
            "contacts_max": int(cnt.max()),
            "contact_capacity": self.capacity,
            "list_overflow": bool(self.overflow.numpy()[0]),
            "neighbor_list_max": int(self.list_lengths().max()),
            "retired": int((~live).sum()),
            "omega_max": float(np.linalg.norm(w[live], axis=1).max()) if live.any() else 0.0,
        }
        if self.params.cohesion:
            nb = self.nbridge[self.cur].numpy()[: p.count]
            out["bridges_mean"] = float(nb[live].mean()) if live.any() else 0.0
            # pairs held only by a liquid bridge (apart, short of rupture); each pair has two entries
            out["bridges_apart"] = int((self._entry_states() == dc.SLOT_BRIDGE).sum() // 2)
        return out

    def state_arrays(self) -> dict:
        """The list with its history (``contact_flag``: 4 j + state per entry), its order and build
        positions, the wall springs and the bridge counts: a checkpoint continues bitwise."""
        return {"contact_flag": self.entry[0], "contact_xi": self.xi_h[0], "contact_count": self.count[0],
                "list_order": self.order, "list_rank": self.rank, "list_x_build": self.x_build,
                "wall_mask": self.wall_mask, "wall_xi": self.wall_xi,
                "bridge_count": self.nbridge[self.cur], "time": self.time}

    def after_load(self, step: int):
        self.overflow.zero_()
        for a in self.bvol:  # the cache belonged to the entries before the load
            a.zero_()

    def device_bytes(self) -> int:
        arrs = self.count + self.entry + self.xi_h + self.nbridge + self.bvol + self.bforce
        arrs += [self.order, self.rank, self.x_build, self.rebuild_flag, self.wall_mask, self.wall_xi]
        arrs += [self.force, self.torque, self.roll, self.overflow, self.time, self.cyl_a, self.cyl_b]
        arrs += [self.bridge_table.force, self.bridge_table.sat_lnv, self.bridge_table.sat_force]
        return int(sum(a.capacity for a in arrs)) + int(self.grid.bytes)

    def energy(self) -> dict:
        """Mechanical energy in J (host, O(N^2) in the pair search: for tests with a few hundred particles):
        translational and rotational kinetic, gravitational (relative to z = 0 along the gravity vector) and
        the elastic energy of the normal and tangential springs of particle and wall contacts."""
        p = self.p
        n = p.count
        live = p.active.numpy()[:n] != 0
        x = p.x.numpy()[:n].astype(np.float64)
        v = p.v.numpy()[:n].astype(np.float64)
        w = self.omega.numpy()[:n].astype(np.float64)
        r = p.radius.numpy()[:n].astype(np.float64)
        m = p.mass.numpy()[:n].astype(np.float64)
        g = np.array([self.gravity[0], self.gravity[1], self.gravity[2]], np.float64)
        soil = self.scene.soil
        k, kt = soil.stiffness, soil.stiffness * soil.tangential_stiffness_ratio
        ke = 0.5 * (m * (v ** 2).sum(1))[live].sum()
        kr = 0.5 * (0.4 * m * r * r * (w ** 2).sum(1))[live].sum()
        pe = -(m * (x @ g))[live].sum()
        el = 0.0
        idx = np.nonzero(live)[0]
        for a in idx:
            d = np.linalg.norm(x[idx] - x[a], axis=1)
            ov = r[idx] + r[a] - d
            ov[idx == a] = 0.0
            el += 0.25 * k * (np.maximum(ov, 0.0) ** 2).sum()  # half of each pair per side
        b = self.boundary
        lo, hi = np.array([b.lo[0], b.lo[1], b.lo[2]]), np.array([b.hi[0], b.hi[1], b.hi[2]])
        for f in range(6):
            if (b.open_faces >> f) & 1:
                continue
            a = f // 2
            dist = (x[idx, a] - lo[a]) if f % 2 == 0 else (hi[a] - x[idx, a])
            el += 0.5 * k * (np.maximum(r[idx] - dist, 0.0) ** 2).sum()
        part, xi, _ = self.slots()
        xi = xi.astype(np.float64)
        s2 = (xi ** 2).sum(-1)
        wall = part < -1
        pair = part >= 0
        et = 0.5 * kt * (s2 * wall)[live].sum() + 0.25 * kt * (s2 * pair)[live].sum()
        return {"kinetic": float(ke), "rotational": float(kr), "gravity": float(pe), "elastic": float(el + et),
                "total": float(ke + kr + pe + el + et)}
