"""The simulation: a scene's model, state and controls on one device, the solvers its modules switch on, and
the step.

Every solver derives from :class:`warp_sphdem.solvers.base.Solver` and is built from the model, the state
and the controls alone. One outer step of ``dt`` seconds: the water solver, if any, advances by ``dt``; the
soil solver by ``substeps`` DEM steps of ``dt / substeps``; a coupling solver, when the scene couples the
phases, owns both and orders them itself. Then the step counter advances on the device (it opens the outlet
at ``domain.outlet.open_time``), each phase passes the boundary/guard kernel (:mod:`warp_sphdem.guard`), and
a groundwater supply (``water.supply``, :mod:`warp_sphdem.solvers.supply`) puts retired water back. The
step is device work only, so on CUDA a run of steps is captured once as a graph and replayed.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np
import warp as wp

from warp_sphdem import guard
from warp_sphdem import parallel
from warp_sphdem.guard import Diverged, GuardTrip
from warp_sphdem.kernels import guard as gk
from warp_sphdem.model import build as build_model
from warp_sphdem.scene.config import SceneError
from warp_sphdem.scene.schema import Scene
from warp_sphdem.state import Particles, frame_array

__all__ = ["Simulation", "Diverged", "GuardTrip", "default_device", "frame_array", "choose_dt", "settle_soil"]


def default_device() -> str:
    """The first CUDA device, else the CPU."""
    if wp.get_cuda_device_count() > 0:
        return "cuda:0"
    return "cpu"


def choose_dt(scene: Scene, solvers: dict, log=print) -> tuple[float, int]:
    """Outer step (s) and DEM sub-steps. The outer step is the water's (else the soil's), bounded by the
    coupling's explicit drag; a requested ``time.dt`` above the stable limit is reduced with a warning when
    ``time.auto_dt`` is on, refused (SceneError) otherwise; the step is then shortened to divide
    ``time.output_interval`` so that frames land on exact times."""
    t = scene.time
    soil, water, coupling = solvers.get("soil"), solvers.get("water"), solvers.get("coupling")
    outer, who = (water, "water") if water is not None else (soil, "soil")
    if outer is None:
        return (t.dt if t.dt > 0 else t.output_interval), 1
    limit = outer.dt_limit()
    dt = t.dt if t.dt > 0 else outer.dt_suggested()
    if coupling is not None and coupling.dt_limit() < limit:
        outer, who, limit = coupling, "coupling", coupling.dt_limit()
        if t.dt <= 0:
            dt = min(dt, coupling.dt_suggested())
    if dt > limit:
        msg = f"time.dt: {dt:.4g} s exceeds the stable limit {limit:.4g} s of the {who} ({outer.limit_reason()})"
        if not t.auto_dt or t.dt <= 0:
            raise SceneError(f"{scene.scene.name}: {msg}; allowed: dt <= {limit:.4g} s, or 0 for automatic")
        log(f"warning: {msg}; using {limit:.4g} s")
        dt = limit
    per_frame = max(1, math.ceil(t.output_interval / dt - 1e-9))
    dt = t.output_interval / per_frame
    substeps = 1
    if water is not None and soil is not None:
        substeps = t.dem_substeps if t.dem_substeps > 0 else max(1, math.ceil(dt / soil.dt_suggested() - 1e-9))
        if dt / substeps > soil.dt_limit():
            raise SceneError(f"{scene.scene.name}: time.dem_substeps: {substeps} gives a DEM step "
                             f"{dt / substeps:.4g} s above the soil's stable limit {soil.dt_limit():.4g} s; "
                             f"allowed: >= {math.ceil(dt / soil.dt_limit())}")
    return dt, substeps


def settle_soil(dem, outlet_open: wp.array, duration: float, log=print):
    """Dry pre-settle (``soil.settle_time``): the DEM alone, outlet closed, for ``duration`` s at its own step,
    then every grain brought to rest (velocity and spin zeroed; contact springs and bridges kept, so the bed
    stays in the equilibrium it reached). It runs before the water solver and the coupling are built, so the
    pore water is laid into the settled bed at rest density instead of being squeezed out by the compaction
    of the fill in the first coupled steps. Not part of the simulated time."""
    p = dem.p
    if p.count == 0:
        return
    dt = dem.dt_suggested()
    n = max(1, math.ceil(duration / dt - 1e-9))
    was_open = outlet_open.numpy().copy()
    outlet_open.zero_()
    t0 = _time.perf_counter()
    for _ in range(n):
        dem.step(duration / n)
    dem.check(0)
    v = p.v.numpy()[: p.count]
    if not np.all(np.isfinite(v)) or not np.all(np.isfinite(p.x.numpy()[: p.count])):
        raise Diverged(f"soil.settle_time: the dry pre-settle of {duration:g} s diverged (non-finite state); "
                       f"allowed: a fill without overlapping grains, or settle_time = 0")
    vmax = float(np.linalg.norm(v, axis=1).max())
    p.v.zero_()
    dem.omega.zero_()
    dem.time.zero_()
    outlet_open.assign(was_open)
    log(f"settled the soil for {duration:g} s ({n} DEM steps, {_time.perf_counter() - t0:.1f} s wall; "
        f"max speed {vmax:.3g} m/s before rest)")


class Simulation:
    """A scene's :class:`~warp_sphdem.model.Model`, :class:`~warp_sphdem.state.State` and
    :class:`~warp_sphdem.state.Control` on one device, the solvers its modules switch on, and the step."""

    def __init__(self, scene: Scene, device: str | None = None, *, log=print, presettle: bool = True):
        """``presettle=False`` leaves out the dry pre-settle (``soil.settle_time``): for a run that restores a
        checkpoint, whose state (the settled bed and the pore-water masses fitted to it) replaces it anyway."""
        self.scene = scene
        self._presettle = bool(presettle)
        self.log = log
        self.model, self.state, self.control = build_model(scene, device or default_device())
        self.device = self.model.device
        self.phases: dict[str, Particles] = {k: Particles(self.model.phases[k], ps)
                                             for k, ps in self.state.phases.items()}
        self.status = wp.zeros(gk.GUARD_STATUS_SIZE, dtype=wp.int32, device=self.device)
        guard.reset(self.status)
        self.time = 0.0
        self.step_count = 0
        self.solvers = self._make_solvers()
        self.dt, self.substeps = choose_dt(scene, self.solvers, self.log)
        self.speed_limit = guard.speed_limit(scene, self.phases)
        self.supply = None
        if self.water is not None and scene.water.supply.enabled:
            from warp_sphdem.solvers.supply import WaterSupply

            self.supply = WaterSupply(self.model, self.state, self.control, self.dt, self.solvers["water"],
                                      self.solvers.get("coupling"))
        self.use_graph = self.device.is_cuda and scene.time.cuda_graph
        self._graphs = {}
        self.wall_time = 0.0
        # the multi-rank driver under ``mpiexec -n N`` (N > 1), else None: the single-device step
        self.parallel = parallel.attach(self)
        self.use_graph = self.use_graph and self.parallel is None  # its exchanges synchronise

    # ---- set-up -------------------------------------------------------------------------------------
    @property
    def soil(self) -> Particles | None:
        return self.phases.get("soil")

    @property
    def water(self) -> Particles | None:
        return self.phases.get("water")

    @property
    def gravity(self):
        return self.model.gravity

    @property
    def boundary(self):
        return self.model.boundary

    @property
    def outlet_open(self) -> wp.array:
        return self.control.outlet_open

    @property
    def step_dev(self) -> wp.array:
        return self.state.step

    def particle_counts(self) -> dict:
        return {k: p.count for k, p in self.phases.items()}

    def _make_solvers(self) -> dict:
        m = self.scene.modules
        model, state, control = self.model, self.state, self.control
        solvers = {}
        if self.soil is not None:
            if m.dem:
                from warp_sphdem.solvers.dem import DemSolver

                solvers["soil"] = DemSolver(model, state, control)
                if self.scene.soil.settle_time > 0.0 and self._presettle:
                    self._settle(solvers["soil"], self.scene.soil.settle_time)
            else:
                from warp_sphdem.solvers.ballistic import BallisticSolver

                solvers["soil"] = BallisticSolver(model, state, control)
        if self.water is not None:
            from warp_sphdem.solvers.isph import IsphSolver

            solvers["water"] = IsphSolver(model, state, control, log=self.log)
        if m.coupling:
            from warp_sphdem.solvers.coupling import CouplingSolver

            solvers["coupling"] = CouplingSolver(model, state, control, solvers.get("soil"), solvers.get("water"))
        return solvers

    def _settle(self, dem, duration: float):
        settle_soil(dem, self.outlet_open, duration, self.log)

    # ---- stepping -----------------------------------------------------------------------------------
    def step(self):
        """One outer step: device work only."""
        dt = self.dt
        coupling = self.solvers.get("coupling")
        if self.parallel is not None:
            self.parallel.advance_phases(dt, self.substeps)
        elif coupling is not None:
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
            (self.parallel.supply_step if self.parallel is not None else self.supply.step)()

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

    def check_guard(self, whole: bool = True) -> GuardTrip | None:
        """Each solver's own checks (e.g. a DEM contact-slot overflow raises a SceneError naming the key),
        then the guard flags (one host synchronisation). On several ranks the flags are first reduced (the
        driver's ``sync``, :mod:`warp_sphdem.parallel`), and with ``whole`` every rank first gathers the
        whole state, as frames, checkpoints and the end read it; a check that trips gathers it too."""
        if self.parallel is None:
            whole = True
        else:
            self.parallel.sync(whole)
        try:
            for solver in self.solvers.values():
                solver.check(self.step_count)
        except Exception:
            if not whole:
                self.parallel.sync(True)
            raise
        trip = guard.read(self.status, self.phases, self.step_count, self.time)
        if trip is not None and not whole:
            self.parallel.sync(True)
            trip = guard.read(self.status, self.phases, self.step_count, self.time)
        return trip

    def describe_trip(self, trip: GuardTrip) -> str:
        return guard.describe(trip, self.phases, limit=self.speed_limit,
                              guard_interval=self.scene.time.guard_interval, dt=self.dt, substeps=self.substeps)

    # ---- reporting ----------------------------------------------------------------------------------
    def numpy(self, phase: str, names=None) -> dict:
        """Host copies of a phase's particles (``"soil"`` or ``"water"``), keyed by field name:
        :meth:`warp_sphdem.state.Particles.numpy`. Synchronises."""
        if phase not in self.phases:
            raise KeyError(f"phase '{phase}' is not in this scene; it has: {', '.join(self.phases) or 'none'}")
        return self.phases[phase].numpy(names)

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
            total += int(s.device_bytes())
        if self.supply is not None:
            total += self.supply.device_bytes()
        return total

    def stats(self) -> dict:
        out = {}
        for name, s in self.solvers.items():
            st = s.stats()
            if st:
                out[name] = st
        if self.parallel is not None:  # every rank calls it: a reduction
            out["parallel"] = self.parallel.stats()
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
                trip = self.check_guard(whole=due_frame)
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
            for k, a in s.state_arrays().items():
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
            s.after_load(self.step_count)
        if self.parallel is not None:
            self.parallel.after_load()
        if self.supply is not None:
            self.supply.after_load(self.step_count)
