"""Simulation state as structure-of-arrays on a Warp device, one :class:`Particles` per phase."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

__all__ = ["Particles", "make_particles"]


@dataclass
class Particles:
    """One phase's particles. Every array has ``count`` rows (at least 1, so kernels always get storage).

    ``fields`` holds the per-particle arrays a solver adds (``omega``, ``pressure``...); ``state_keys``
    names those that a checkpoint must hold to continue the run.
    """

    phase: str
    count: int
    x: wp.array  # vec3, m
    v: wp.array  # vec3, m/s
    radius: wp.array  # float, m
    mass: wp.array  # float, kg
    active: wp.array  # int32, 0 once retired
    fixed: wp.array  # int32, 1 = held in place
    ids: wp.array  # int32, stable particle id
    saturation: wp.array  # float, 0 dry .. 1 saturated (soil)
    fields: dict = field(default_factory=dict)
    state_keys: list = field(default_factory=lambda: ["x", "v", "active", "saturation"])

    @property
    def device(self):
        return self.x.device

    def array(self, name: str) -> wp.array:
        if name in self.fields:
            return self.fields[name]
        return getattr(self, name)

    def add_field(self, name: str, dtype, *, state: bool = False, init=None) -> wp.array:
        if name not in self.fields:
            n = max(self.count, 1)
            if init is None:
                arr = wp.zeros(n, dtype=dtype, device=self.device)
            else:
                arr = wp.array(np.asarray(init), dtype=dtype, device=self.device)
            self.fields[name] = arr
        if state and name not in self.state_keys:
            self.state_keys.append(name)
        return self.fields[name]

    def state_arrays(self) -> dict:
        return {k: self.array(k) for k in self.state_keys}

    def bytes(self) -> int:
        arrs = [self.x, self.v, self.radius, self.mass, self.active, self.fixed, self.ids, self.saturation]
        arrs += list(self.fields.values())
        return int(sum(a.capacity for a in arrs))


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) >= n:
        return a
    pad = np.zeros((n - len(a),) + a.shape[1:], dtype=a.dtype)
    return np.concatenate([a, pad])


def make_particles(phase: str, host: dict, density: float, device) -> Particles:
    """Upload a phase built by :func:`warp_sphdem.scene.builder.build_phase`; mass from the sphere volume
    (soil) or from the cubic cell of the lattice spacing (water: m = rho d^3)."""
    n = len(host["position"])
    m = max(n, 1)
    r = host["radius"].astype(np.float64)
    if phase == "soil":
        mass = density * (4.0 / 3.0) * np.pi * r ** 3
    else:
        mass = density * (2.0 * r) ** 3
    active = np.asarray(host.get("active", np.ones(n)), dtype=np.int32)
    return Particles(
        phase=phase,
        count=n,
        x=wp.array(_pad(host["position"], m), dtype=wp.vec3, device=device),
        v=wp.array(_pad(host["velocity"], m), dtype=wp.vec3, device=device),
        radius=wp.array(_pad(host["radius"], m), dtype=float, device=device),
        mass=wp.array(_pad(mass.astype(np.float32), m), dtype=float, device=device),
        active=wp.array(_pad(active, m), dtype=wp.int32, device=device),
        fixed=wp.array(_pad(host["fixed"], m), dtype=wp.int32, device=device),
        ids=wp.array(_pad(host["id"], m), dtype=wp.int32, device=device),
        saturation=wp.array(_pad(host["saturation"], m), dtype=float, device=device),
    )
