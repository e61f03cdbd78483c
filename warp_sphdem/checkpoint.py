"""Checkpoints: everything needed to continue a run, written atomically (temporary file, then rename).

``checkpoint.h5``: attrs ``time`` (s), ``step``, ``dt`` (s), ``substeps``, ``scene``; one dataset per
state array (``soil/x``, ``soil/v``, ..., ``solver/soil/contact_partner``...). A run killed while writing
leaves the previous checkpoint intact, because the new one only replaces it by ``os.replace``.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import warp as wp

__all__ = ["save_checkpoint", "load_checkpoint", "Snapshot"]


def _write(path: Path, arrays: dict, attrs: dict):
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        for k, v in attrs.items():
            f.attrs[k] = v
        for k, a in arrays.items():
            f.create_dataset(k, data=a)
        f.flush()
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(sim, path: Path, *, arrays: dict | None = None, time=None, step=None):
    host = {k: a.numpy() for k, a in (arrays or sim.state_arrays()).items()}
    attrs = dict(time=float(sim.time if time is None else time), step=int(sim.step_count if step is None else step),
                 dt=float(sim.dt), substeps=int(sim.substeps), scene=sim.scene.scene.name)
    _write(path, host, attrs)


def load_checkpoint(path: Path):
    with h5py.File(path, "r") as f:
        attrs = dict(f.attrs)
        arrays = {}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                arrays[name] = obj[()]
        f.visititems(visit)
    return arrays, attrs


class Snapshot:
    """A device-side copy of the state taken after each passed guard check (device copies only, no host
    synchronisation), saved as ``last_good.h5`` if the run later diverges."""

    def __init__(self, sim):
        self.sim = sim
        live = sim.state_arrays()
        self.buffers = {k: wp.empty_like(a) for k, a in live.items()}
        self.time = sim.time
        self.step = sim.step_count
        self.take()

    def take(self):
        for k, a in self.sim.state_arrays().items():
            wp.copy(self.buffers[k], a)
        self.time = self.sim.time
        self.step = self.sim.step_count

    def save(self, path: Path):
        save_checkpoint(self.sim, path, arrays=self.buffers, time=self.time, step=self.step)
