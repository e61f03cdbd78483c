"""Checkpoints: everything needed to continue a run, written atomically (temporary file, then rename).

``checkpoint.h5``: attrs ``format``, ``time`` (s), ``step``, ``dt`` (s), ``substeps``, ``scene``,
``numbering/<phase>`` (a digest of the phase's ids and radii in slot order: the datasets are rows of slots,
and the slots of a scene follow from its build) and, for the simulation or a solver holding a host random
generator (``.rng``, a ``numpy.random.Generator``), its state as JSON in ``rng/<owner>``; one dataset per
device state array of :meth:`Simulation.state_arrays` (``soil/x``, ``soil/v``, ``soil/active``,
``soil/retired_step``..., ``solver/soil/<key>`` for contact history, bridges and the like). Device-side
random numbers in kernels are seeded from the step count, so they need no state here.

Crash safety: the new file is written as ``checkpoint.h5.tmp``, flushed and fsynced, then renamed over the
old one with ``os.replace`` (atomic on POSIX) and the folder fsynced. A run killed at any moment leaves
either the previous or the new checkpoint, never a torn one. On ``--resume``, frames written after the
checkpoint (a killed run goes on writing frames between checkpoints) are dropped from ``frames.h5`` by
:func:`prune_frames` so the continued run appends without duplicates.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np
import warp as wp

from warp_sphdem.parallel import barrier, is_writer

__all__ = ["save_checkpoint", "load_checkpoint", "restore_checkpoint", "prune_frames", "Snapshot", "FORMAT"]

FORMAT = "warp-sphdem-checkpoint/1"


def _fsync_dir(folder: Path):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write(path: Path, arrays: dict, attrs: dict):
    if not is_writer():  # several ranks hold the same gathered state: rank 0 writes it
        return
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
    _fsync_dir(path.parent)


def _rng_owners(sim) -> dict:
    owners = {"sim": sim}
    owners.update({f"solver_{k}": s for k, s in getattr(sim, "solvers", {}).items()})
    return {k: o.rng for k, o in owners.items() if isinstance(getattr(o, "rng", None), np.random.Generator)}


def numbering(sim) -> dict:
    """``numbering/<phase>``: a digest of each phase's ids and radii in slot order. The state arrays are
    rows of slots, and the constants of a slot (radius, mass, fixed, region) come from the scene's build,
    so a checkpoint fits only a build that numbers the particles alike."""
    out = {}
    for name, p in sim.phases.items():
        h = hashlib.sha1(np.ascontiguousarray(p.ids.numpy()[: p.count]).tobytes())
        h.update(np.ascontiguousarray(p.radius.numpy()[: p.count]).tobytes())
        out[f"numbering/{name}"] = h.hexdigest()[:16]
    return out


def save_checkpoint(sim, path: Path, *, arrays: dict | None = None, time=None, step=None):
    host = {k: a.numpy() for k, a in (arrays or sim.state_arrays()).items()}
    attrs = dict(format=FORMAT, time=float(sim.time if time is None else time),
                 step=int(sim.step_count if step is None else step), dt=float(sim.dt), substeps=int(sim.substeps),
                 scene=sim.scene.scene.name, **numbering(sim))
    for owner, rng in _rng_owners(sim).items():
        attrs[f"rng/{owner}"] = json.dumps(rng.bit_generator.state)
    _write(path, host, attrs)


def load_checkpoint(path: Path):
    """(arrays, attrs) of a checkpoint file: arrays keyed as :meth:`Simulation.state_arrays`."""
    with h5py.File(path, "r") as f:
        attrs = dict(f.attrs)
        arrays = {}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                arrays[name] = obj[()]
        f.visititems(visit)
    return arrays, attrs


def restore_checkpoint(sim, path: Path) -> dict:
    """Load ``path`` into ``sim`` (state arrays, time, step, RNG states) after checking it belongs to this
    scene and time stepping; returns the checkpoint's attrs. A mismatch raises SceneError."""
    from warp_sphdem.scene.config import SceneError

    path = Path(path)
    try:
        arrays, attrs = load_checkpoint(path)
    except OSError as e:
        raise SceneError(f"--resume: {path} is not a readable checkpoint ({e})") from None
    name = str(attrs.get("scene", ""))
    if name != sim.scene.scene.name:
        raise SceneError(f"--resume: {path} is a checkpoint of scene '{name}', not '{sim.scene.scene.name}'")
    dt = float(attrs["dt"])
    if abs(dt - sim.dt) > 1e-9 * max(dt, sim.dt) or int(attrs.get("substeps", 1)) != int(sim.substeps):
        # time is step * dt: a different step would shift every later time and frame
        raise SceneError(f"--resume: time step {sim.dt:.6g} s x {sim.substeps} DEM sub-steps differs from the "
                         f"checkpoint's {dt:.6g} s x {int(attrs.get('substeps', 1))}; allowed: the run's own "
                         f"time settings")
    for key, digest in numbering(sim).items():
        if str(attrs.get(key, "")) != digest:
            raise SceneError(f"--resume: {path} numbers the {key.split('/')[1]} particles otherwise than this "
                             f"scene's build ({key} {attrs.get(key, 'absent')}, the build's {digest}); allowed: "
                             f"a checkpoint of the same scene and settings, written by this version")
    try:
        sim.load_state(arrays, time=float(attrs["time"]), step=int(attrs["step"]))
    except ValueError as e:
        raise SceneError(f"--resume: {path} does not match the scene ({e})") from None
    for owner, rng in _rng_owners(sim).items():
        key = f"rng/{owner}"
        if key in attrs:
            rng.bit_generator.state = json.loads(attrs[key])
    return attrs


def prune_frames(path: Path, step: int, *, log=print) -> int:
    """Drop the frames of ``frames.h5`` written after ``step`` (the resumed checkpoint); returns how many.
    A file that cannot be opened (killed while HDF5 metadata was being written) is kept aside as
    ``frames.h5.damaged`` and the run's frames restart at the checkpoint; one locked by another process is
    left as it is and the resume stops (SceneError: exit 2). On several ranks rank 0 alone changes the file,
    while no other rank reads it (HDF5 locks the file)."""
    barrier()
    try:
        return _prune_frames(Path(path), step, log) if is_writer() else 0
    finally:
        barrier()


def _prune_frames(path: Path, step: int, log) -> int:
    if not path.exists():
        return 0
    try:
        with h5py.File(path, "a") as f:
            frames = f["frames"]
            late = []
            for key in sorted(frames):
                g = frames[key]
                if "step" not in g.attrs or int(g.attrs["step"]) > int(step):
                    late.append(key)
            for key in late:
                del frames[key]
        if late:
            log(f"resume: dropped {len(late)} frame(s) written after the checkpoint (step {step})")
        return len(late)
    except (OSError, KeyError) as e:
        if isinstance(e, OSError) and ("lock" in str(e).lower() or getattr(e, "errno", None) == 11):
            # another process has it open (a viewer, a render): the file is whole, so it must not be set aside
            from warp_sphdem.scene.config import SceneError

            raise SceneError(f"--resume: {path} is open in another process (HDF5 file lock: {e}); close it "
                             f"and resume again") from None
        aside = path.with_name(path.name + ".damaged")
        os.replace(path, aside)
        log(f"resume: {path.name} was unreadable ({e}); kept as {aside.name}, frames restart at step {step}")
        return 0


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
        # on several ranks a guard check between frames leaves each rank its own slab: which rows it owns
        # goes with the copy, and :meth:`save` gathers the copy from its owners
        self.layout = self.sim.parallel.layout() if self.sim.parallel is not None else None

    @property
    def bytes(self) -> int:
        """Device bytes the copy holds."""
        return int(sum(b.capacity for b in self.buffers.values()))

    def save(self, path: Path) -> bool:
        """Writes the copy (on several ranks a collective: the live state becomes the copy, gathered)."""
        if self.layout is not None:
            for k, a in self.sim.state_arrays().items():
                wp.copy(a, self.buffers[k])
            self.sim.parallel.restore(self.layout)
            self.sim.parallel.sync(True)
            save_checkpoint(self.sim, path, time=self.time, step=self.step)
            return True
        save_checkpoint(self.sim, path, arrays=self.buffers, time=self.time, step=self.step)
        return True


class NoSnapshot:
    """``time.last_good = false``: no copy of the state is kept, and a stopped run saves none."""

    bytes = 0

    def take(self):
        pass

    def save(self, path: Path) -> bool:
        return False
