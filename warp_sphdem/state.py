"""What changes during a run: each phase's particle arrays and solver fields, the device step counter, and
the controls that the step itself switches (the floor outlet).

Every per-particle field a solver reads or writes is declared once, in :data:`FIELDS`, with its dtype,
initial value, whether a checkpoint holds it, and which part of the model needs it; :func:`make_state`
allocates exactly the fields a scene's modules need (no SPH arrays in a dry DEM scene).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

__all__ = ["FIELDS", "FieldSpec", "PhaseState", "State", "Control", "Particles", "make_state", "frame_array",
           "FIELD_ARRAYS"]


@dataclass(frozen=True)
class FieldSpec:
    phase: str  # "soil" or "water"
    name: str
    dtype: object
    needs: str  # "always", "dem", "sph", "coupling" or "supply": the part of the model that uses it
    state: bool = False  # held by a checkpoint (changes in a way the run cannot recompute)
    init: object = 0  # initial value of every row; "water.density" reads the scene's rest density
    doc: str = ""


FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("soil", "retired_step", wp.int32, "always", True, -1, "step at which the particle left (-1: active)"),
    FieldSpec("water", "retired_step", wp.int32, "always", True, -1, "step at which the particle left (-1: active)"),
    FieldSpec("soil", "omega", wp.vec3, "dem", True, 0, "angular velocity, rad/s"),
    FieldSpec("soil", "external_force", wp.vec3, "dem", False, 0, "fluid force on the grain from the coupling, N"),
    FieldSpec("water", "porosity", float, "sph", False, 1.0, "porosity eps of the particle's position (1: clear)"),
    FieldSpec("water", "resistance", wp.vec3, "sph", False, 0, "porous resistance gamma per unit mass, m/s^2"),
    FieldSpec("water", "pressure", float, "sph", True, 0, "pressure, Pa"),
    FieldSpec("water", "density", float, "sph", False, "water.density", "kernel-sum density, kg/m^3"),
    FieldSpec("water", "free_surface", wp.int32, "sph", False, 0, "1 on the free surface"),
    FieldSpec("water", "nu_t", float, "sph", False, 0, "eddy viscosity, m^2/s"),
    FieldSpec("water", "solid_velocity", wp.vec3, "coupling", False, 0, "soil velocity at the particle, m/s"),
    FieldSpec("water", "force_on_fluid", wp.vec3, "coupling", False, 0, "interaction force per unit volume, N/m^3"),
    FieldSpec("soil", "drag", wp.vec3, "coupling", False, 0, "drag force on the grain, N"),
    FieldSpec("soil", "buoyancy", wp.vec3, "coupling", False, 0, "pressure-gradient force on the grain, N"),
    FieldSpec("soil", "water_shepard", float, "coupling", False, 0, "Shepard sum of the water at the grain"),
    FieldSpec("soil", "fluid_porosity", float, "coupling", False, 1.0, "porosity of the water at the grain"),
    FieldSpec("soil", "fluid_velocity", wp.vec3, "coupling", False, 0, "Darcy velocity of the water at the grain, m/s"),
    FieldSpec("water", "supply_count", wp.int32, "supply", True, 0, "times the supply has placed the particle"),
)

BASE_STATE_KEYS = ("x", "v", "active", "saturation")


@dataclass
class PhaseState:
    """One phase's changing arrays, ``count`` rows each (at least 1, so kernels always get storage)."""

    phase: str
    count: int
    x: wp.array  # vec3, m
    v: wp.array  # vec3, m/s (water: the Darcy velocity eps v_f)
    active: wp.array  # int32, 0 once retired
    saturation: wp.array  # float, 0 dry .. 1 saturated (soil)
    fields: dict = field(default_factory=dict)  # name -> array, as declared in FIELDS
    state_keys: list = field(default_factory=lambda: list(BASE_STATE_KEYS))


@dataclass
class State:
    phases: dict  # name -> PhaseState
    step: wp.array  # int32[1]: the step number on the device, so a captured graph of steps stays correct

    @property
    def soil(self) -> PhaseState | None:
        return self.phases.get("soil")

    @property
    def water(self) -> PhaseState | None:
        return self.phases.get("water")


@dataclass
class Control:
    """Switches that the step sets on the device and the solvers read."""

    outlet_open: wp.array  # int32[1]: 1 open, 0 shut, OUTLET_CLOSING in the step the supply shuts it


class Particles:
    """One phase as host code sees it: the model's constants and the state's arrays side by side (read by
    metrics, outputs and tests; the solvers take the same arrays)."""

    def __init__(self, model_phase, state_phase: PhaseState):
        self.model_phase = model_phase
        self.state_phase = state_phase

    phase = property(lambda self: self.state_phase.phase)
    count = property(lambda self: self.state_phase.count)
    x = property(lambda self: self.state_phase.x)
    v = property(lambda self: self.state_phase.v)
    active = property(lambda self: self.state_phase.active)
    saturation = property(lambda self: self.state_phase.saturation)
    fields = property(lambda self: self.state_phase.fields)
    state_keys = property(lambda self: self.state_phase.state_keys)
    radius = property(lambda self: self.model_phase.radius)
    mass = property(lambda self: self.model_phase.mass)
    ids = property(lambda self: self.model_phase.ids)
    fixed = property(lambda self: self.model_phase.fixed)

    @property
    def device(self):
        return self.state_phase.x.device

    def array(self, name: str) -> wp.array:
        if name in self.fields:
            return self.fields[name]
        return getattr(self, name)

    def state_arrays(self) -> dict:
        return {k: self.array(k) for k in self.state_keys}

    def numpy(self, names=None) -> dict:
        """Host copies of the phase's ``count`` rows (synchronises), keyed by output field name
        (``position``, ``velocity``, ``radius``, ``mass``, ``id``, ``active``, ``saturation`` and every
        declared field the phase holds); ``names`` picks some."""
        if names is None:
            names = list(BASE_FIELDS) + list(self.fields)
        out = {}
        for n in names:
            a = frame_array(self, n)
            if a is None:
                raise KeyError(f"{self.phase} has no field '{n}'; it has: {', '.join(list(BASE_FIELDS) + list(self.fields))}")
            out[n] = a.numpy()[: self.count]
        return out

    def bytes(self) -> int:
        arrs = [self.x, self.v, self.radius, self.mass, self.active, self.fixed, self.ids, self.saturation]
        arrs += list(self.fields.values())
        return int(sum(a.capacity for a in arrs))


# output field name -> Particles attribute, where they differ (frames.h5 and the metrics use the field names)
FIELD_ARRAYS = {"position": "x", "velocity": "v", "id": "ids"}
BASE_FIELDS = ("position", "velocity", "radius", "mass", "id", "active", "saturation")


def frame_array(p: Particles, name: str):
    """The device array behind output field ``name`` of phase ``p``, or None where the phase has none."""
    key = FIELD_ARRAYS.get(name, name)
    if key in ("x", "v", "radius", "ids", "saturation", "mass", "active") or key in p.fields:
        return p.array(key)
    return None


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) >= n:
        return a
    pad = np.zeros((n - len(a),) + a.shape[1:], dtype=a.dtype)
    return np.concatenate([a, pad])


def needed_parts(scene, phases) -> set:
    """The parts of the model a scene switches on, as FieldSpec.needs names them."""
    m = scene.modules
    parts = {"always"}
    if "soil" in phases and m.dem:
        parts.add("dem")
    if "water" in phases:
        parts.add("sph")
        if scene.water.supply.enabled:
            parts.add("supply")
    if m.coupling and "soil" in phases and "water" in phases:
        parts.add("coupling")
    return parts


def make_phase_state(phase: str, host: dict, scene, parts: set, device) -> PhaseState:
    """Upload the changing arrays of a phase built by :func:`warp_sphdem.scene.builder.build_phase` and
    allocate its declared fields."""
    n = len(host["position"])
    m = max(n, 1)
    active = np.asarray(host.get("active", np.ones(n)), dtype=np.int32)
    ps = PhaseState(
        phase=phase,
        count=n,
        x=wp.array(_pad(host["position"], m), dtype=wp.vec3, device=device),
        v=wp.array(_pad(host["velocity"], m), dtype=wp.vec3, device=device),
        active=wp.array(_pad(active, m), dtype=wp.int32, device=device),
        saturation=wp.array(_pad(host["saturation"], m), dtype=float, device=device),
    )
    for f in FIELDS:
        if f.phase != phase or f.needs not in parts:
            continue
        init = float(scene.water.density) if f.init == "water.density" else f.init
        if init == 0:
            arr = wp.zeros(m, dtype=f.dtype, device=device)
        else:
            np_dtype = np.int32 if f.dtype == wp.int32 else np.float32
            arr = wp.array(np.full(m, init, np_dtype), dtype=f.dtype, device=device)
        ps.fields[f.name] = arr
        if f.state:
            ps.state_keys.append(f.name)
    return ps


def make_state(phases: dict, scene, parts: set, device) -> State:
    """``phases``: phase name -> host arrays of :func:`~warp_sphdem.scene.builder.build_phase`."""
    return State(phases={k: make_phase_state(k, h, scene, parts, device) for k, h in phases.items()},
                 step=wp.zeros(1, dtype=wp.int32, device=device))
