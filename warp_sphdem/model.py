"""What stays constant through a run, built once from the scene: the device, gravity, the box boundary with
its outlet, and each phase's per-particle constants (radius, mass, id, fixed flag).

:func:`build` is the model builder: it places the particles of the scene's regions
(:func:`warp_sphdem.scene.builder.build_phase`) and returns the :class:`Model`, the initial
:class:`~warp_sphdem.state.State` and the :class:`~warp_sphdem.state.Control`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from warp_sphdem.kernels import guard as gk
from warp_sphdem.scene.builder import build_phase
from warp_sphdem.scene.schema import WALL_NAMES, Scene
from warp_sphdem.state import Control, State, _pad, make_state, needed_parts

__all__ = ["Model", "PhaseModel", "build"]


@dataclass
class PhaseModel:
    """One phase's constants, ``count`` rows each (at least 1). Mass: the sphere's (soil) or the lattice
    cell's m = rho d^3 (water); the coupling refits the pore water's masses to the settled bed at set-up."""

    phase: str
    count: int
    density: float  # kg/m^3
    radius: wp.array  # float, m
    mass: wp.array  # float, kg
    ids: wp.array  # int32, stable particle id
    fixed: wp.array  # int32, 1 = held in place
    porosity: np.ndarray  # float64 (host), the nominal porosity of each particle's region (1: clear water)
    reserve: int = 0  # the last rows: the water supply's reserve (inactive at the start)


@dataclass
class Model:
    scene: Scene
    device: object  # warp Device
    gravity: wp.vec3  # m/s^2 (zero with modules.gravity off)
    boundary: object  # kernels.guard.Boundary: box, open faces, floor outlet (reads Control.outlet_open)
    phases: dict  # name -> PhaseModel
    parts: set  # the parts of the model the scene switches on (state.FieldSpec.needs)

    @property
    def soil(self) -> PhaseModel | None:
        return self.phases.get("soil")

    @property
    def water(self) -> PhaseModel | None:
        return self.phases.get("water")


def water_particle_mass(density: float, radius) -> np.ndarray:
    """Mass (kg, float32) of SPH water particles of radius r (m): density x (2 r)^3, the lattice cell
    (porous regions' masses are fitted later by the coupling)."""
    r = np.asarray(radius, dtype=np.float32).astype(np.float64)
    return (density * (2.0 * r) ** 3).astype(np.float32)


def _phase_model(phase: str, host: dict, density: float, device) -> PhaseModel:
    n = len(host["position"])
    m = max(n, 1)
    r = host["radius"].astype(np.float64)
    mass = density * (4.0 / 3.0) * np.pi * r ** 3 if phase == "soil" else water_particle_mass(density, host["radius"])
    return PhaseModel(
        phase=phase, count=n, density=float(density),
        radius=wp.array(_pad(host["radius"], m), dtype=float, device=device),
        mass=wp.array(_pad(mass.astype(np.float32), m), dtype=float, device=device),
        ids=wp.array(_pad(host["id"], m), dtype=wp.int32, device=device),
        fixed=wp.array(_pad(host["fixed"], m), dtype=wp.int32, device=device),
        porosity=host["porosity"], reserve=int(host["reserve"]),
    )


def _boundary(scene: Scene, outlet_open: wp.array):
    d = scene.domain
    b = gk.Boundary()
    b.lo = wp.vec3(*d.lo)
    b.hi = wp.vec3(*d.hi)
    mask = 0
    for f, name in enumerate(WALL_NAMES):
        if name not in d.walls:
            mask |= 1 << f
    b.open_faces = mask
    b.outlet = 1 if d.outlet.shape == "rect" else 0
    b.outlet_open = outlet_open
    c, s = d.outlet.center, d.outlet.size
    b.outlet_lo = wp.vec2(c[0] - 0.5 * s[0], c[1] - 0.5 * s[1])
    b.outlet_hi = wp.vec2(c[0] + 0.5 * s[0], c[1] + 0.5 * s[1])
    b.margin = 2.0 * max(scene.soil.diameter, scene.water.spacing)
    return b


def build(scene: Scene, device) -> tuple[Model, State, Control]:
    """Place the scene's particles on ``device``: a phase exists only where the scene needs it (soil with
    soil regions or DEM on, water with SPH on)."""
    device = wp.get_device(device)
    m = scene.modules
    g = scene.domain.gravity if m.gravity else [0.0, 0.0, 0.0]
    host = {}
    soil = build_phase(scene, "soil")
    if len(soil["position"]) or m.dem:
        host["soil"] = soil
    if m.sph:
        host["water"] = build_phase(scene, "water")
    density = {"soil": scene.soil.density, "water": scene.water.density}
    parts = needed_parts(scene, host)
    control = Control(outlet_open=wp.array([1 if scene.domain.outlet.open_time <= 0.0 else 0], dtype=wp.int32,
                                           device=device))
    model = Model(scene=scene, device=device, gravity=wp.vec3(*[float(c) for c in g]),
                  boundary=_boundary(scene, control.outlet_open),
                  phases={k: _phase_model(k, h, density[k], device) for k, h in host.items()}, parts=parts)
    return model, make_state(host, scene, parts, device), control
