"""Metric plugins of the coupled SPH-DEM scenes: ``settling`` (settling-sphere: a grain's terminal velocity
against the solver's own drag law), ``permeameter`` (the flux through a fixed packed bed against Ergun
1952) and ``ground_collapse`` (the paper's section 5.2: discharged masses, surface settlement, the cavity
above the outlet and its roof collapses, the water table). Each class's docstring defines its keys.

Metrics read each frame's own fields, never the live state, so that a resumed run replays its earlier
frames from ``frames.h5``. The Ergun reference is the solver's own law
(:func:`warp_sphdem.solvers.closures.ergun_coefficients`).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from warp_sphdem.metrics.registry import register
from warp_sphdem.solvers.closures import (ergun_coefficients, ergun_flux, schiller_naumann_terminal_velocity,
                                          terminal_velocity)

__all__ = ["Settling", "Permeameter", "GroundCollapse", "cavity_width", "roof_collapses",
           "PERMEAMETER_TIMES_FRACTION"]

PERMEAMETER_TIMES_FRACTION = (0.3, 0.8)
PERMEAMETER_WINDOW_S = 0.1  # +- seconds of the least-squares line through h_w(t) and of the averages of the
# bed gradient and flux: a layer of water particles crossing the bed top moves the head by one spacing at
# once, and the discrete particle flow pulses the bed pressure on ~30 ms


def _series(curve):
    return [[float(t), float(v)] for t, v in curve]


@register("settling")
class Settling:
    """Grain 0 settling in still water. ``terminal_velocity`` (m/s): its mean downward speed over the terminal
    window, the frames after t_0 = 3 v_SN / g' (g' = g (1 - rho_f / rho_s), v_SN the Schiller-Naumann value: a
    quadratic-drag fall is within 0.5 % of terminal after 3 such times) while the grain is more than two
    kernel radii (4.8 d) above the floor; ``porosity_seen`` the mean over the window of the porosity
    interpolated at the grain (the one its drag uses); ``terminal_velocity_reference`` the drag law of the
    solver solved analytically at that porosity (:func:`warp_sphdem.solvers.closures.terminal_velocity`);
    ``slip_velocity`` the mean |v_f - v_s| at the grain; ``schiller_naumann_velocity`` the unbounded-fluid
    value; ``velocity_curve`` [[time_s, m/s], ...]."""

    needs = ("position", "velocity", "fluid_porosity", "fluid_velocity")

    def __init__(self, sim):
        sc = sim.scene
        self.sim = sim
        p = sim.soil
        self.d = float(2.0 * p.radius.numpy()[0])
        self.g = float(np.linalg.norm([sim.gravity[0], sim.gravity[1], sim.gravity[2]]))
        self.rho_s, self.rho_f, self.nu = sc.soil.density, sc.water.density, sc.water.kinematic_viscosity
        self.v_sn = schiller_naumann_terminal_velocity(d=self.d, rho_s=self.rho_s, rho_f=self.rho_f, nu=self.nu,
                                                       g=self.g, device=str(sim.device))
        self.t0 = 3.0 * self.v_sn / (self.g * (1.0 - self.rho_f / self.rho_s))
        self.z_min = sc.domain.lo[2] + 2.0 * 2.4 * sc.water.spacing
        self.rows = []  # t, z, v_z, eps, slip

    def frame(self, sim, fields):
        # each frame's own fields, never the live state: a resumed run replays its earlier frames from frames.h5
        f = fields["soil"]
        eps = float(f["fluid_porosity"][0]) if "fluid_porosity" in f else 1.0
        u = f["fluid_velocity"][0].astype(np.float64) if "fluid_velocity" in f else np.zeros(3)
        v = f["velocity"][0].astype(np.float64)
        self.rows.append((float(sim.time), float(f["position"][0, 2]), float(v[2]), eps,
                          float(np.linalg.norm(u - v))))

    def result(self, sim):
        a = np.asarray(self.rows, dtype=np.float64).reshape(-1, 5)
        out = {"velocity_curve": [[float(t), float(-vz)] for t, vz in a[:, [0, 2]]],
               "schiller_naumann_velocity": float(self.v_sn), "terminal_window_start_s": float(self.t0)}
        win = (a[:, 0] >= self.t0) & (a[:, 1] > self.z_min)
        out["terminal_window_frames"] = int(win.sum())
        if win.sum() < 2:
            out.update(terminal_velocity=None, terminal_velocity_reference=None, porosity_seen=None)
            return out
        eps = float(a[win, 3].mean())
        cp = sim.scene.coupling
        ref = terminal_velocity(eps, d=self.d, rho_s=self.rho_s, rho_f=self.rho_f, nu=self.nu, g=self.g,
                                alpha_c=cp.ergun_alpha, beta_c=cp.ergun_beta, eps_switch=cp.wen_yu_switch,
                                device=str(sim.device))
        vt = float(-a[win, 2].mean())
        out.update(terminal_velocity=vt, terminal_velocity_reference=float(ref), porosity_seen=eps,
                   slip_velocity=float(a[win, 4].mean()), terminal_velocity_rel_error=float(vt / ref - 1.0),
                   terminal_velocity_vs_schiller_naumann=float(vt / self.v_sn - 1.0))
        return out


@register("permeameter")
class Permeameter:
    """Falling-head permeameter, a fixed bed (fixed soil) of length L under a water column over an open floor. At
    each instant t of ``metric_times`` (the two entries of :data:`PERMEAMETER_TIMES_FRACTION` of time.end),
    over +- :data:`PERMEAMETER_WINDOW_S`: the head h_w (water volume above the bed over its cross-section,
    mean over the window) and the flux q = -dh_w/dt (superficial velocity, m/s: slope of a least-squares line
    through h_w(t)); the driving gradient G = dP/dz + rho_f g measured in the bed's interior (least-squares
    P(z) of the water more than one kernel radius from either end, where the interpolated porosity is the
    bed's: the piezometers of a lab permeameter), mean over the window. ``flux`` [[time_s, m/s], ...] is q,
    ``flux_ergun`` [[time_s, m/s], ...] Ergun (1952) for the bed's nominal porosity (its solid volume over its
    box) and grain size at the measured G: the test of the bed. Also per instant: ``head_m``,
    ``gradient_bed_pa_m``, ``gradient_nominal_pa_m`` rho_f g (h_w + L) / L (P = 0 at the open floor) and
    ``flux_ergun_nominal`` Ergun there (includes entry/exit/outlet losses: not a test of the bed),
    ``flux_bed_interior`` (the superficial velocity in the interior from the particles, sum (m/rho_f)
    v_bar/eps over its volume), ``inertial_fraction`` B U / (A + B U) of Ergun at the measured G;
    ``porosity_bed``, ``porosity_bed_measured`` (mean porosity of the water particles inside the bed, from the
    coupling). The comparison is made on the bed itself, as a lab permeameter reads it with piezometers at the
    sample's ends: the driving gradient is measured in the water inside the bed's interior, not inferred from
    the nominal head, which also pays the bed entry/exit, the open-floor outlet and the column's unsteadiness."""

    needs = ("position", "velocity", "pressure", "porosity")

    def __init__(self, sim):
        sc = sim.scene
        ps, pw = sim.soil, sim.water
        xs = ps.x.numpy()[: ps.count].astype(np.float64)
        r = ps.radius.numpy()[: ps.count].astype(np.float64)
        fixed = ps.fixed.numpy()[: ps.count] != 0
        bed = [rg for rg in sc.regions if rg.phase == "soil" and rg.fixed and rg.shape == "box"]
        if bed:
            lo, hi = np.asarray(bed[0].lo), np.asarray(bed[0].hi)
        else:
            lo, hi = xs[fixed].min(0) - r.max(), xs[fixed].max(0) + r.max()
        self.bed_lo, self.bed_hi = lo, hi
        self.L = float(hi[2] - lo[2])
        self.area = float((hi[0] - lo[0]) * (hi[1] - lo[1]))
        self.eps = 1.0 - float((4.0 / 3.0 * math.pi * r[fixed] ** 3).sum()) / (self.area * self.L)
        self.d = float(2.0 * np.median(r[fixed]))
        self.rho, self.nu = float(sc.water.density), float(sc.water.kinematic_viscosity)
        self.g = float(np.linalg.norm([sim.gravity[0], sim.gravity[1], sim.gravity[2]]))
        self.cp = sc.coupling
        self.mass = pw.mass.numpy()[: pw.count].astype(np.float64)
        self.times = [f * sc.time.end for f in PERMEAMETER_TIMES_FRACTION]
        reach = 2.4 * sc.water.spacing  # SPH kernel radius: the porosity is the bed's beyond it
        self.z_in = (float(lo[2]) + reach, float(hi[2]) - reach)
        self.rows = []  # t, head, eps in bed, gradient in the interior, superficial velocity in the interior

    def frame(self, sim, fields):
        # each frame's own fields, never the live state: a resumed run replays its earlier frames from frames.h5
        f = fields["water"]
        x = f["position"].astype(np.float64)
        live = f["active"] != 0
        above = live & (x[:, 2] > self.bed_hi[2])
        head = float(self.mass[above].sum() / self.rho / self.area)
        inside = live & (x[:, 2] < self.bed_hi[2] - 2.4 * sim.scene.water.spacing) & (x[:, 2] > self.bed_lo[2])
        eps = f["porosity"].astype(np.float64)
        p = f["pressure"].astype(np.float64)
        v = f["velocity"].astype(np.float64)
        core = live & (x[:, 2] > self.z_in[0]) & (x[:, 2] < self.z_in[1])
        grad = float("nan")
        u = float("nan")
        if core.sum() >= 5 and self.z_in[1] > self.z_in[0]:
            # downward flow: the resistance is held by P rising upward beyond hydrostatic, -dP/dz_down - rho g
            grad = float(np.polyfit(x[core, 2], p[core], 1)[0]) + self.rho * self.g
            # superficial velocity: water volume (m / rho_f) times intrinsic velocity v_bar / eps, per bulk
            # volume of the slab: counts the water that is there, even where the particles are packed unevenly
            vol = self.area * (self.z_in[1] - self.z_in[0])
            u = float(-(self.mass[core] / self.rho * v[core, 2] / eps[core]).sum() / vol)
        self.rows.append((float(sim.time), head, float(eps[inside].mean()) if inside.any() else float("nan"),
                          grad, u))

    def result(self, sim):
        a = np.asarray(self.rows, dtype=np.float64).reshape(-1, 5)
        out = {"porosity_bed": self.eps, "grain_diameter_m": self.d, "bed_length_m": self.L,
               "porosity_bed_measured": float(np.nanmean(a[:, 2])) if len(a) else None,
               "interior_m": [float(self.z_in[0]), float(self.z_in[1])],
               "head_curve": [[float(t), float(h)] for t, h in a[:, :2]]}
        keys = ("flux", "flux_ergun", "head_m", "inertial_fraction", "gradient_bed_pa_m", "gradient_nominal_pa_m",
                "flux_ergun_nominal", "flux_bed_interior")
        ser = {k: [] for k in keys}
        dev = str(sim.device)  # the closures evaluated where the run's kernels are built
        aa, bb = ergun_coefficients(self.eps, self.d, self.rho, self.nu, self.cp.ergun_alpha, self.cp.ergun_beta, dev)
        for t in self.times:
            k = int(np.argmin(np.abs(a[:, 0] - t))) if len(a) else 0
            w = max(1, int(round(PERMEAMETER_WINDOW_S / sim.scene.time.output_interval)))
            if k < w or k > len(a) - 1 - w:
                continue
            seg = a[k - w: k + w + 1]
            q = -float(np.polyfit(seg[:, 0], seg[:, 1], 1)[0])
            h = float(seg[:, 1].mean())
            grad = float(np.nanmean(seg[:, 3]))
            u = ergun_flux(grad, self.eps, self.d, self.rho, self.nu, self.cp.ergun_alpha, self.cp.ergun_beta, dev)
            g_nom = self.rho * self.g * (h + self.L) / self.L
            tk = float(a[k, 0])
            ser["flux"].append([tk, q])
            ser["flux_ergun"].append([tk, u])
            ser["head_m"].append([tk, h])
            ser["inertial_fraction"].append([tk, bb * u / (aa + bb * u) if u > 0 else 0.0])
            ser["gradient_bed_pa_m"].append([tk, grad])
            ser["gradient_nominal_pa_m"].append([tk, g_nom])
            ser["flux_ergun_nominal"].append([tk, ergun_flux(g_nom, self.eps, self.d, self.rho, self.nu,
                                                             self.cp.ergun_alpha, self.cp.ergun_beta, dev)])
            ser["flux_bed_interior"].append([tk, float(np.nanmean(seg[:, 4]))])
        out.update({k: _series(v) for k, v in ser.items()})
        out["flux_rel_error"] = [float(q / u - 1.0) if u > 0 else None
                                 for (_, q), (_, u) in zip(ser["flux"], ser["flux_ergun"])]
        return out


def grouped_percentile(group: np.ndarray, values: np.ndarray, groups: int, q: float, empty: float) -> np.ndarray:
    """``np.percentile(values[group == g], q)`` (its default linear method, the same arithmetic) for every
    g in ``range(groups)`` with one sort instead of a pass over the values per group; ``empty`` where a
    group has no value. Per frame of the main job this is the metric's cost (132,570 grains at seed)."""
    out = np.full(groups, float(empty))
    if len(values) == 0:
        return out
    # values sorted, then grouped by a stable sort (radix on 16-bit group numbers): 4 times faster than lexsort
    order = np.argsort(values)
    gdt = np.int16 if groups < 2 ** 15 else np.int64
    order = order[np.argsort(group[order].astype(gdt), kind="stable")]
    v, g = values[order], group[order]
    n = np.bincount(g, minlength=groups)
    start = np.concatenate(([0], np.cumsum(n)[:-1]))
    has = n > 0
    idx = (q / 100.0) * (n[has] - 1).astype(np.float64)
    below = np.floor(idx)
    t = idx - below
    a = v[start[has] + below.astype(np.int64)]
    b = v[start[has] + np.minimum(below.astype(np.int64) + 1, n[has] - 1)]
    # numpy's _lerp: from below for t < 0.5, from above otherwise
    out[has] = np.where(t >= 0.5, b - (b - a) * (1.0 - t), a + (b - a) * t)
    return out


def cavity_width(x: np.ndarray, r: np.ndarray, lo, hi, cell: float, ref_count: float, outlet_lo: float,
                 outlet_hi: float) -> tuple[float, float]:
    """Width (m) and height (m) of the roofed void above the outlet; see :class:`GroundCollapse`."""
    s = cavity_shape(x, r, lo, hi, cell, ref_count, outlet_lo, outlet_hi)
    return s["width"], s["height"]


def cavity_shape(x: np.ndarray, r: np.ndarray, lo, hi, cell: float, ref_count: float, outlet_lo: float,
                 outlet_hi: float) -> dict:
    """The roofed void above the outlet: ``width`` (m, widest row), ``height`` (m, z of that row),
    ``roof`` (m, top of the highest void row: the hollow's ceiling above the floor) and ``area`` (m^2, of the
    void region in the x-z plane); see :class:`GroundCollapse`."""
    nx = max(1, int(math.ceil((hi[0] - lo[0]) / cell)))
    nz = max(1, int(math.ceil((hi[2] - lo[2]) / cell)))
    ix = np.clip(((x[:, 0] - lo[0]) / cell).astype(int), 0, nx - 1)
    iz = np.clip(((x[:, 2] - lo[2]) / cell).astype(int), 0, nz - 1)
    count = np.zeros((nx, nz))
    np.add.at(count, (ix, iz), 1.0)
    top = grouped_percentile(ix, x[:, 2] + r, nx, 95.0, empty=lo[2])
    zc = lo[2] + (np.arange(nz) + 0.5) * cell
    void = (count < 0.5 * ref_count) & (zc[None, :] < top[:, None] - cell)
    xc = lo[0] + (np.arange(nx) + 0.5) * cell
    # seeded from every void cell in the column over the opening, not only the floor row: when the roof
    # falls in, its debris plugs the opening while the hollow stays open above it
    seeds = [(c, k) for c in range(nx) if outlet_lo - cell <= xc[c] <= outlet_hi + cell
             for k in range(nz) if void[c, k]]
    seen = np.zeros_like(void)
    q = deque(seeds)
    for s in seeds:
        seen[s] = True
    while q:
        c, k = q.popleft()
        for dc, dk in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = c + dc, k + dk
            if 0 <= a < nx and 0 <= b < nz and void[a, b] and not seen[a, b]:
                seen[a, b] = True
                q.append((a, b))
    best, zbest, roof = 0.0, 0.0, 0.0
    for k in range(nz):
        cols = np.nonzero(seen[:, k])[0]
        if len(cols):
            w = (cols.max() - cols.min() + 1) * cell
            roof = float(zc[k] + 0.5 * cell - lo[2])
            if w > best:
                best, zbest = w, float(zc[k])
    return {"width": float(best), "height": float(zbest), "roof": roof, "area": float(seen.sum()) * cell * cell}


def roof_collapses(roof_curve, cell: float) -> list:
    """[[time_s, before_m, after_m], ...]: the frames of ``roof_curve`` ([[time_s, roof_m], ...], the cavity's
    ceiling) at which it rose by more than ``cell`` (m) since the frame before. The first roof (from 0, no
    hollow yet) is the hollow opening, not a collapse, and is not counted."""
    out = []
    for (_, a), (t1, b) in zip(roof_curve[:-1], roof_curve[1:]):
        if a > 0.0 and b - a > cell * (1.0 + 1e-6):
            out.append([float(t1), float(a), float(b)])
    return out


@register("ground_collapse")
class GroundCollapse:
    """The box of soil with groundwater over a floor outlet (paper 5.2). Per frame, as [[time_s, value], ...]:
    ``discharged_soil_kg`` and ``discharged_water_kg`` (mass that left through the outlet, of each phase; with
    a groundwater supply, ``water.supply``, the water counts each pass of a particle that came back, and
    ``supplied_water_kg`` is the mass put back along the walls, from the outflow or from the supply's reserve,
    ``reserve_water_kg``), ``surface_settlement_m`` (drop of the soil surface above the outlet against t = 0:
    the surface of an x-column of width 2 d_s is its 95th-percentile grain top, averaged over the columns
    whose centre lies over the opening), ``cavity_width_m``: soil is binned in (x, z) cells of 2 d_s (all y);
    a cell is void when its grain count is below half the mean count of the cells filled at t = 0, and lies
    below its column's surface by more than one cell (a roofed hollow, not the open funnel or the air above);
    the cavity is the 4-connected void region reached from the void cells in the column above the opening (at
    any height: a hollow over the debris of a fallen roof that plugs the opening counts); its width is the
    largest horizontal extent of that region in one row (0 while there is none). ``cavity_height_m`` the
    height of the row where it is widest, ``cavity_roof_m`` the top of its highest row (the hollow's ceiling
    above the floor), ``cavity_area_m2`` its area in the x-z plane; ``water_table_m`` [[time_s, m], ...] the
    95th-percentile water height away from the outlet. ``roof_collapses`` [[time_s, roof_before_m,
    roof_after_m], ...]: the frames at which the ceiling rose by more than one cell (2 d_s) since the frame
    before, a roof (or a slab of it) falling in; ``roof_collapse_count`` their number (the paper's repeated
    cycle reads as more than one; the count is at the frame interval's resolution: two falls within one
    interval read as one)."""

    needs = ("position", "radius", "supply_count")  # supply_count: stored only where water.supply runs

    def __init__(self, sim):
        sc = sim.scene
        self.lo, self.hi = np.asarray(sc.domain.lo, float), np.asarray(sc.domain.hi, float)
        ps, pw = sim.soil, sim.water
        self.ms = ps.mass.numpy()[: ps.count].astype(np.float64)
        self.mw = pw.mass.numpy()[: pw.count].astype(np.float64) if pw is not None else np.zeros(0)
        # the supply's reserve (the last particles; water.supply.reserve) starts out of the box, not discharged
        self.reserve = np.zeros(len(self.mw), bool)
        nr = sim.model.water.reserve if pw is not None else 0
        if nr:
            self.reserve[len(self.mw) - nr:] = True
        r = ps.radius.numpy()[: ps.count].astype(np.float64)
        self.cell = 4.0 * float(np.median(r))  # 2 d_s
        o = sc.domain.outlet
        self.o_lo = o.center[0] - 0.5 * o.size[0]
        self.o_hi = o.center[0] + 0.5 * o.size[0]
        x = ps.x.numpy()[: ps.count].astype(np.float64)
        nx = int(math.ceil((self.hi[0] - self.lo[0]) / self.cell))
        nz = int(math.ceil((self.hi[2] - self.lo[2]) / self.cell))
        ix = np.clip(((x[:, 0] - self.lo[0]) / self.cell).astype(int), 0, nx - 1)
        iz = np.clip(((x[:, 2] - self.lo[2]) / self.cell).astype(int), 0, nz - 1)
        count = np.zeros((nx, nz))
        np.add.at(count, (ix, iz), 1.0)
        # cells fully inside the fill: below the top row that holds grains
        full = count[:, : max(1, int(iz.max()))]
        self.ref_count = float(full[full > 0].mean()) if (full > 0).any() else 1.0
        self.surface0 = self._surface(x, r)
        self.curves = {k: [] for k in ("discharged_soil_kg", "discharged_water_kg", "cavity_width_m",
                                       "cavity_height_m", "cavity_roof_m", "cavity_area_m2", "surface_settlement_m",
                                       "water_table_m")}

    def _surface(self, x, r):
        c = self.cell
        k = np.arange(int(math.ceil((self.hi[0] - self.lo[0]) / c)))
        xc = self.lo[0] + (k + 0.5) * c
        over = k[(self.o_lo <= xc) & (xc <= self.o_hi)]
        if len(over) == 0:
            return float(self.lo[2])
        col = np.floor((x[:, 0] - self.lo[0]) / c).astype(np.int64)
        keep = (col >= over[0]) & (col <= over[-1])
        tops = grouped_percentile(col[keep] - over[0], x[keep, 2] + r[keep], len(over), 95.0, empty=self.lo[2])
        return float(np.mean(tops))

    def frame(self, sim, fields):
        t = float(sim.time)
        f = fields["soil"]
        live = f["active"] != 0
        x = f["position"][live].astype(np.float64)
        r = f["radius"][live].astype(np.float64)
        self.curves["discharged_soil_kg"].append([t, float(self.ms[~live].sum())])
        if "water" in fields:
            lw = fields["water"]["active"] != 0
            # a supplied particle left once for each time it came back, and again if it is out now
            back = fields["water"].get("supply_count")
            # each return followed an exit, and a particle out now left once more; a reserve particle's first
            # entry followed none
            came = back if back is not None else 0
            passes = np.maximum(came + (~lw) - self.reserve, 0).astype(np.float64)
            self.curves["discharged_water_kg"].append([t, float((self.mw * passes).sum())])
            if back is not None:
                self.curves.setdefault("supplied_water_kg", []).append([t, float((self.mw * back).sum())])
            # the frame's own positions, never the live state: a resumed run replays its earlier frames
            xw = fields["water"]["position"][lw].astype(np.float64)
            far = np.abs(xw[:, 0] - 0.5 * (self.o_lo + self.o_hi)) > 0.25 * (self.hi[0] - self.lo[0])
            wt = float(np.percentile(xw[far, 2], 95)) if far.any() else 0.0
            self.curves["water_table_m"].append([t, wt])
        cs = cavity_shape(x, r, self.lo, self.hi, self.cell, self.ref_count, self.o_lo, self.o_hi) if len(x) \
            else {"width": 0.0, "height": 0.0, "roof": 0.0, "area": 0.0}
        self.curves["cavity_width_m"].append([t, cs["width"]])
        self.curves["cavity_height_m"].append([t, cs["height"]])
        self.curves["cavity_roof_m"].append([t, cs["roof"]])
        self.curves["cavity_area_m2"].append([t, cs["area"]])
        self.curves["surface_settlement_m"].append([t, self.surface0 - self._surface(x, r) if len(x) else 0.0])

    def result(self, sim):
        out = {k: _series(v) for k, v in self.curves.items()}
        cw = np.asarray(self.curves["cavity_width_m"]).reshape(-1, 2)
        ss = np.asarray(self.curves["surface_settlement_m"]).reshape(-1, 2)
        out["cavity_width_max_m"] = float(cw[:, 1].max()) if len(cw) else 0.0
        out["roof_collapses"] = roof_collapses(self.curves["cavity_roof_m"], self.cell)
        out["roof_collapse_count"] = len(out["roof_collapses"])
        out["surface_settlement_final_m"] = float(ss[-1, 1]) if len(ss) else 0.0
        ds = self.curves["discharged_soil_kg"]
        out["discharged_soil_final_kg"] = ds[-1][1] if ds else 0.0
        dw = self.curves["discharged_water_kg"]
        out["discharged_water_final_kg"] = dw[-1][1] if dw else 0.0
        out["initial_soil_kg"] = float(self.ms.sum())
        out["initial_water_kg"] = float(self.mw[~self.reserve].sum())
        if self.reserve.any():
            out["reserve_water_kg"] = float(self.mw[self.reserve].sum())
        return out
