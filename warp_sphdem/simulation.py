"""The simulation: particles of each phase on one device, the solvers a scene switches on, the step.

A solver (``BallisticSolver``, ``DemSolver``, ``IsphSolver``) is built as ``Solver(sim, particles)`` and
offers:

- ``dt_limit()``: the largest stable time step in s (a hard limit; requests above it are refused or
  reduced), and ``dt_suggested()``: the step it picks when the scene gives none;
- ``step(dt)``: advance its phase by ``dt`` seconds with device work only (no host synchronisation, no
  allocation), so that a sequence of steps can be captured in a CUDA graph;
- ``stats()``: a dict of host-side statistics for ``summary.json`` (may synchronise; called per frame).

The step (one outer step of ``dt`` seconds): the water solver, if any, advances by ``dt``; the soil solver
advances by ``substeps`` DEM steps of ``dt / substeps``; a coupling solver, when the scene couples the
phases, owns both and orders them itself. Then each phase passes the boundary/guard kernel, and a
groundwater supply (``water.supply``, :mod:`warp_sphdem.solvers.supply`) puts retired water back along its walls.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np
import warp as wp

from warp_sphdem.scene.builder import build_phase
from warp_sphdem.scene.config import SceneError
from warp_sphdem.kernels import guard as gk
from warp_sphdem.scene.schema import WALL_NAMES
from warp_sphdem.scene.schema import Scene
from warp_sphdem.state import Particles, make_particles

__all__ = ["Simulation", "Diverged", "GuardTrip"]


class Diverged(RuntimeError):
    """The divergence guard tripped; the message names phase, particle, step and the likely cause."""


@dataclass
class GuardTrip:
    phase: str
    code: int
    particle: int
    step: int
    time: float


_CAUSES = {
    gk.GUARD_NONFINITE: ("a non-finite (NaN/Inf) position or velocity",
                         "time step too large for the contact stiffness, sound speed or viscosity, "
                         "or a failed pressure solve"),
    gk.GUARD_SPEED: ("a speed above the bound of {limit:.3g} m/s",
                     "time step too large for the stiffness (energy is being created), or overlapping "
                     "initial particles"),
    gk.GUARD_OUTSIDE: ("a position outside the domain past a solid wall",
                       "particles tunnel through walls: time step too large for the wall stiffness"),
}


# output field name -> Phase array name, where they differ (frames.h5 and the metrics use the field names)
FIELD_ARRAYS = {"position": "x", "velocity": "v", "id": "ids"}


def frame_array(p, name: str):
    """The device array behind output field ``name`` of phase ``p``, or None where the phase has none."""
    key = FIELD_ARRAYS.get(name, name)
    if key in ("x", "v", "radius", "ids", "saturation", "mass", "active") or key in p.fields:
        return p.array(key)
    return None


def default_device() -> str:
    if wp.get_cuda_device_count() > 0:
        return "cuda:0"
    return "cpu"


class Simulation:
    def __init__(self, scene: Scene, device: str | None = None, *, log=print, presettle: bool = True):
        """``presettle=False`` leaves out the dry pre-settle (``soil.settle_time``): for a run that restores a
        checkpoint, whose state (the settled bed and the pore-water masses fitted to it) replaces it anyway."""
        self.scene = scene
        self._presettle = bool(presettle)
        self.device = wp.get_device(device or default_device())
        self.log = log
        m = scene.modules
        g = scene.domain.gravity if m.gravity else [0.0, 0.0, 0.0]
        self.gravity = wp.vec3(*[float(c) for c in g])

        self.phases: dict[str, Particles] = {}
        soil = build_phase(scene, "soil")
        if len(soil["position"]) or m.dem:
            self.phases["soil"] = make_particles("soil", soil, scene.soil.density, self.device)
        if m.sph:
            water = build_phase(scene, "water")
            self.phases["water"] = make_particles("water", water, scene.water.density, self.device)
        for p in self.phases.values():
            p.add_field("retired_step", wp.int32, state=True, init=np.full(max(p.count, 1), -1, np.int32))

        self.boundary = self._make_boundary()
        self.status = wp.zeros(gk.GUARD_STATUS_SIZE, dtype=wp.int32, device=self.device)
        self._reset_status()
        # the pre-settle runs inside _make_solvers; its messages read the step count (before t = 0: 0)
        self.time = 0.0
        self.step_count = 0
        self.solvers = self._make_solvers()
        self.dt, self.substeps = self._choose_dt()
        self.speed_limit = self._speed_limit()
        self.time = 0.0
        self.step_count = 0
        self.step_dev = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.supply = None
        if self.water is not None and scene.water.supply.enabled:
            from warp_sphdem.solvers.supply import WaterSupply

            self.supply = WaterSupply(self)
        self.use_graph = self.device.is_cuda and scene.time.cuda_graph
        self._graphs = {}
        self.wall_time = 0.0

    # ---- set-up -------------------------------------------------------------------------------------
    @property
    def soil(self) -> Particles | None:
        return self.phases.get("soil")

    @property
    def water(self) -> Particles | None:
        return self.phases.get("water")

    def particle_counts(self) -> dict:
        return {k: p.count for k, p in self.phases.items()}

    def _make_boundary(self):
        d = self.scene.domain
        b = gk.Boundary()
        b.lo = wp.vec3(*d.lo)
        b.hi = wp.vec3(*d.hi)
        mask = 0
        for f, name in enumerate(WALL_NAMES):
            if name not in d.walls:
                mask |= 1 << f
        b.open_faces = mask
        b.outlet = 1 if d.outlet.shape == "rect" else 0
        self.outlet_open = wp.array([1 if d.outlet.open_time <= 0.0 else 0], dtype=wp.int32, device=self.device)
        b.outlet_open = self.outlet_open
        c, s = d.outlet.center, d.outlet.size
        b.outlet_lo = wp.vec2(c[0] - 0.5 * s[0], c[1] - 0.5 * s[1])
        b.outlet_hi = wp.vec2(c[0] + 0.5 * s[0], c[1] + 0.5 * s[1])
        b.margin = 2.0 * max(self.scene.soil.diameter, self.scene.water.spacing)
        return b

    def _make_solvers(self) -> dict:
        m = self.scene.modules
        solvers = {}
        if self.soil is not None:
            if m.dem:
                from warp_sphdem.solvers.dem import DemSolver

                solvers["soil"] = DemSolver(self, self.soil)
                if self.scene.soil.settle_time > 0.0 and self._presettle:
                    self._settle(solvers["soil"], self.scene.soil.settle_time)
            else:
                from warp_sphdem.solvers.ballistic import BallisticSolver

                solvers["soil"] = BallisticSolver(self, self.soil)
        if self.water is not None:
            from warp_sphdem.solvers.isph import IsphSolver

            solvers["water"] = IsphSolver(self, self.water)
        if m.coupling:
            from warp_sphdem.solvers.coupling import CouplingSolver

            solvers["coupling"] = CouplingSolver(self, solvers.get("soil"), solvers.get("water"))
        return solvers

    def _settle(self, dem, duration: float):
        """Dry pre-settle (``soil.settle_time``): the DEM alone, outlet closed, for ``duration`` s at its own
        step, then every grain brought to rest (velocity and spin zeroed; contact springs and bridges kept,
        so the bed stays in the equilibrium it reached). Runs before the water solver and the coupling are
        built, so the pore water is laid into the settled bed at rest density
        (:meth:`warp_sphdem.solvers.coupling.CouplingSolver._initial_pore_water`) instead of being squeezed out by
        the compaction of the fill in the first steps of the coupled run. Not part of the simulated time."""
        p = dem.p
        if p.count == 0:
            return
        dt = dem.dt_suggested()
        n = max(1, math.ceil(duration / dt - 1e-9))
        was_open = self.outlet_open.numpy().copy()
        self.outlet_open.zero_()
        t0 = _time.perf_counter()
        for _ in range(n):
            dem.step(duration / n)
        dem.check()
        v = p.v.numpy()[: p.count]
        if not np.all(np.isfinite(v)) or not np.all(np.isfinite(p.x.numpy()[: p.count])):
            raise Diverged(f"soil.settle_time: the dry pre-settle of {duration:g} s diverged (non-finite state); "
                           f"allowed: a fill without overlapping grains, or settle_time = 0")
        vmax = float(np.linalg.norm(v, axis=1).max())
        p.v.zero_()
        dem.omega.zero_()
        dem.time.zero_()
        self.outlet_open.assign(was_open)
        self.log(f"settled the soil for {duration:g} s ({n} DEM steps, {_time.perf_counter() - t0:.1f} s wall; "
                 f"max speed {vmax:.3g} m/s before rest)")

    def _choose_dt(self):
        """Outer step and DEM sub-steps. A requested dt above a solver's stable limit is reduced with a
        warning when ``time.auto_dt`` is on, refused (SceneError) otherwise."""
        t = self.scene.time
        soil, water = self.solvers.get("soil"), self.solvers.get("water")
        outer = water if water is not None else soil
        if outer is None:
            return (t.dt if t.dt > 0 else t.output_interval), 1
        limit = outer.dt_limit()
        dt = t.dt if t.dt > 0 else outer.dt_suggested()
        coupling = self.solvers.get("coupling")
        if coupling is not None and coupling.dt_limit() < limit:
            outer = coupling  # the explicit drag, not the water, bounds the step
            limit = coupling.dt_limit()
            if t.dt <= 0:
                dt = min(dt, coupling.dt_suggested())
        if dt > limit:
            msg = (f"time.dt: {dt:.4g} s exceeds the stable limit {limit:.4g} s of the "
                   f"{'water' if outer is water else 'coupling' if outer is coupling else 'soil'} ({outer.limit_reason()})")
            if not t.auto_dt or t.dt <= 0:
                raise SceneError(f"{self.scene.scene.name}: {msg}; allowed: dt <= {limit:.4g} s, or 0 for automatic")
            self.log(f"warning: {msg}; using {limit:.4g} s")
            dt = limit
        # whole steps per output frame, so frames land on exact times
        per_frame = max(1, math.ceil(t.output_interval / dt - 1e-9))
        dt = t.output_interval / per_frame
        substeps = 1
        if water is not None and soil is not None:
            substeps = t.dem_substeps if t.dem_substeps > 0 else max(1, math.ceil(dt / soil.dt_suggested() - 1e-9))
            if dt / substeps > soil.dt_limit():
                raise SceneError(f"{self.scene.scene.name}: time.dem_substeps: {substeps} gives a DEM step "
                                 f"{dt / substeps:.4g} s above the soil's stable limit {soil.dt_limit():.4g} s; "
                                 f"allowed: >= {math.ceil(dt / soil.dt_limit())}")
        return dt, substeps

    def _speed_limit(self) -> float:
        t = self.scene.time
        if t.speed_limit > 0:
            return t.speed_limit
        ext = self.scene.domain.extent
        gmag = float(np.linalg.norm(np.asarray(self.scene.domain.gravity)))
        vmax0 = 0.0
        for p in self.phases.values():
            if p.count:
                vmax0 = max(vmax0, float(np.abs(p.v.numpy()).max()))
        return max(20.0 * math.sqrt(2.0 * gmag * max(ext)), 10.0 * vmax0, 1.0)

    # ---- stepping -----------------------------------------------------------------------------------
    def step(self):
        """One outer step: device work only."""
        dt = self.dt
        coupling = self.solvers.get("coupling")
        if coupling is not None:
            coupling.step(dt, self.substeps)
        else:
            water = self.solvers.get("water")
            if water is not None:
                water.step(dt)
            soil = self.solvers.get("soil")
            if soil is not None:
                soil.substeps(dt, self.substeps)
        self.step_count += 1
        self.time = self.step_count * dt  # no drift from summing dt
        # the step number lives on the device too, so that a captured graph of steps stays correct
        wp.launch(gk.advance_counter, dim=1,
                  inputs=[self.step_dev, float(dt), float(self.scene.domain.outlet.open_time), self.outlet_open],
                  device=self.device)
        if self.supply is not None:
            self.supply.gate()
        offset = 0
        for p in self.phases.values():
            if p.count:
                wp.launch(gk.retire_and_check, dim=p.count,
                          inputs=[self.boundary, p.x, p.v, p.radius, p.active, p.fields["retired_step"],
                                  self.step_dev, float(self.speed_limit), self.status, offset],
                          device=self.device)
            offset += p.count
        if self.supply is not None:
            self.supply.step()

    def advance(self, k: int):
        """``k`` steps. On CUDA, runs of an even number of steps are captured once as a CUDA graph and
        replayed (even: the DEM contact slots are double-buffered, so a graph must return them to the
        buffer it started from)."""
        if k <= 0:
            return
        if self.use_graph and k >= 2:
            kk = k - (k % 2)
            graph = self._graphs.get(kk)
            if graph is None:
                try:
                    with wp.ScopedCapture(device=self.device) as cap:
                        for _ in range(kk):
                            self.step()  # records the work and advances the host counters once
                    graph = self._graphs[kk] = cap.graph
                except Exception as e:
                    # host-side solver state already advanced during the failed capture: stop rather
                    # than continue from an inconsistent state
                    raise RuntimeError(f"CUDA graph capture of the step failed ({str(e).splitlines()[0]}); "
                                       f"rerun with --set time.cuda_graph=false") from e
                wp.capture_launch(graph)
            else:
                wp.capture_launch(graph)
                self.step_count += kk
                self.time = self.step_count * self.dt
            k -= kk
        for _ in range(k):
            self.step()

    def _reset_status(self):
        s = np.full(gk.GUARD_STATUS_SIZE, gk.GUARD_NO_PARTICLE, dtype=np.int32)
        s[0] = 0
        self.status.assign(s)

    def check_guard(self) -> GuardTrip | None:
        """Read the guard flags (one host synchronisation); the phase is decoded from the particle index,
        which the guard numbers across the phases."""
        for solver in self.solvers.values():
            if hasattr(solver, "check"):
                solver.check()  # e.g. DEM contact-slot overflow: raises a SceneError naming the key
        s = self.status.numpy()
        if s[0] == gk.GUARD_OK:
            return None
        code = int(s[0])
        idx = int(s[1 + code])
        # the guard numbers particles across the phases in order (soil, then water)
        phase = next(iter(self.phases), "soil")
        for name, p in self.phases.items():
            if idx < p.count:
                phase = name
                break
            idx -= p.count
        return GuardTrip(phase=phase, code=code, particle=idx, step=self.step_count, time=self.time)

    def describe_trip(self, trip: GuardTrip) -> str:
        what, cause = _CAUSES.get(trip.code, ("an unknown failure", "unknown"))
        what = what.format(limit=self.speed_limit)
        p = self.phases.get(trip.phase)
        pid, where = trip.particle, ""
        if p is not None and trip.particle < p.count:
            pid = int(p.ids.numpy()[trip.particle])
            xv = p.x.numpy()[trip.particle]
            vv = p.v.numpy()[trip.particle]
            where = (f" at x = ({xv[0]:.4g}, {xv[1]:.4g}, {xv[2]:.4g}) m, "
                     f"v = ({vv[0]:.3g}, {vv[1]:.3g}, {vv[2]:.3g}) m/s")
        n = int(self.scene.time.guard_interval)
        # the flags gather over the steps between two checks, the lowest index winning: the particle named
        # had the failure at one of those steps, its position and velocity are those of now
        when = "" if n <= 1 else (f" (flagged within the last {n} steps, the lowest index flagged; its state "
                                  f"now; time.guard_interval = 1 stops at the first)")
        return (f"diverged at step {trip.step} (t = {trip.time:.6g} s): {trip.phase} particle {pid}{where} has {what}"
                f"{when}; likely cause: {cause} (dt = {self.dt:.4g} s, {self.substeps} DEM sub-steps)")

    # ---- reporting ----------------------------------------------------------------------------------
    def frame_fields(self, names) -> dict:
        """Host copies of the requested per-particle fields of every phase (synchronises)."""
        out = {}
        for phase, p in self.phases.items():
            f = {"active": p.active.numpy()[: p.count]}
            for n in names:
                a = frame_array(p, n)
                if a is not None:
                    f[n] = a.numpy()[: p.count]
            out[phase] = f
        return out

    def device_bytes(self) -> int:
        total = sum(p.bytes() for p in self.phases.values())
        for s in self.solvers.values():
            total += int(getattr(s, "device_bytes", lambda: 0)())
        if self.supply is not None:
            total += self.supply.device_bytes()
        return total

    def stats(self) -> dict:
        out = {}
        for name, s in self.solvers.items():
            st = s.stats() if hasattr(s, "stats") else {}
            if st:
                out[name] = st
        return out

    def run_until(self, t_end: float, *, on_frame=None, frame_every: int = 1, on_guard=None):
        """Advance to ``t_end`` (s); ``on_frame(sim)`` is called every ``frame_every`` steps."""
        guard_every = self.scene.time.guard_interval
        n_total = max(0, int(round((t_end - self.time) / self.dt)))
        target = self.step_count + n_total
        t0 = _time.perf_counter()
        while self.step_count < target:
            nxt = min(target, (self.step_count // guard_every + 1) * guard_every)
            if on_frame is not None:
                nxt = min(nxt, (self.step_count // frame_every + 1) * frame_every)
            self.advance(nxt - self.step_count)
            due_frame = on_frame is not None and self.step_count % frame_every == 0
            if self.step_count % guard_every == 0 or due_frame:
                trip = self.check_guard()
                if trip is not None:
                    self.wall_time += _time.perf_counter() - t0
                    raise Diverged(self.describe_trip(trip))
                if on_guard is not None:
                    on_guard(self)
            if due_frame:
                on_frame(self)
        trip = self.check_guard()
        self.wall_time += _time.perf_counter() - t0
        if trip is not None:
            raise Diverged(self.describe_trip(trip))

    # ---- state for checkpoints ----------------------------------------------------------------------
    def state_arrays(self) -> dict:
        """Every device array needed to continue the run, keyed ``phase/name`` and ``solver/name/key``."""
        out = {}
        for phase, p in self.phases.items():
            for k, a in p.state_arrays().items():
                out[f"{phase}/{k}"] = a
        for name, s in self.solvers.items():
            for k, a in (s.state_arrays() if hasattr(s, "state_arrays") else {}).items():
                out[f"solver/{name}/{k}"] = a
        return out

    def load_state(self, arrays: dict, *, time: float, step: int):
        live = self.state_arrays()
        missing = sorted(set(live) - set(arrays))
        if missing:
            raise ValueError(f"checkpoint lacks {', '.join(missing)}")
        for k, a in live.items():
            src = np.asarray(arrays[k])
            # vector/matrix dtypes (vec3, mat33...) add their own shape to the host array's
            if src.shape != tuple(a.shape) + tuple(getattr(a.dtype, "_shape_", None) or ()):
                raise ValueError(f"checkpoint array {k} has shape {src.shape}, expected {a.shape}")
            a.assign(src)
        self.step_count = int(step)
        self.step_dev.assign(np.array([self.step_count], dtype=np.int32))
        opened = self.scene.domain.outlet.open_time <= self.step_count * self.dt
        self.outlet_open.assign(np.array([1 if opened else 0], dtype=np.int32))
        self._graphs = {}
        self.time = float(time)
        for s in self.solvers.values():
            if hasattr(s, "after_load"):
                s.after_load()
        if self.supply is not None:
            self.supply.after_load()
