"""Run outputs: ``frames.h5`` (particle fields per output frame) and ``summary.json``.

``frames.h5`` layout (SI units)::

    /                       attrs: format = "warp-sphdem-frames/1", scene, units = "SI"
    /frames/NNNNNN          one group per output frame, attrs: time (s), step
    /frames/NNNNNN/soil     datasets, one row per particle of the phase (retired ones included):
        position (N, 3) float32 m, velocity (N, 3) float32 m/s, radius (N,) float32 m, id (N,) int32,
        active (N,) uint8, and what the scene's output.fields add (omega rad/s, pressure Pa,
        porosity, saturation, density kg/m^3, free_surface)
    /frames/NNNNNN/water    the same for the water phase

The file is opened, appended and closed per frame, so a killed run leaves every finished frame readable
and ``--resume`` appends to it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from warp_sphdem.parallel import barrier, is_writer

__all__ = ["FrameWriter", "read_frames", "write_json_atomic"]

FORMAT = "warp-sphdem-frames/1"


class FrameWriter:
    def __init__(self, path: Path, scene_name: str, *, append: bool = False):
        self.path = Path(path)
        if is_writer() and (not append or not self.path.exists()):  # several ranks: rank 0 writes the file
            with h5py.File(self.path, "w") as f:
                f.attrs["format"] = FORMAT
                f.attrs["scene"] = scene_name
                f.attrs["units"] = "SI"
                f.create_group("frames")
        self.count = 0
        if self.path.exists() and (append or is_writer()):
            with h5py.File(self.path, "r") as f:
                self.count = len(f["frames"])
        barrier()  # every rank has counted the frames before rank 0 appends (HDF5 locks the file)

    def write(self, time: float, step: int, fields: dict) -> int:
        if not is_writer():
            self.count += 1
            return self.count - 1
        with h5py.File(self.path, "a") as f:
            g = f["frames"].create_group(f"{self.count:06d}")
            g.attrs["time"] = float(time)
            g.attrs["step"] = int(step)
            for phase, arrays in fields.items():
                pg = g.create_group(phase)
                for name, a in arrays.items():
                    a = np.asarray(a)
                    if name == "active":
                        a = a.astype(np.uint8)
                    pg.create_dataset(name, data=a)
        self.count += 1
        return self.count - 1


def read_frames(path: Path):
    """Yield (time, step, {phase: {field: array}}) for every frame of ``frames.h5``."""
    with h5py.File(path, "r") as f:
        for key in sorted(f["frames"]):
            g = f["frames"][key]
            yield float(g.attrs["time"]), int(g.attrs["step"]), {
                ph: {n: g[ph][n][()] for n in g[ph]} for ph in g}


def write_json_atomic(path: Path, obj):
    if not is_writer():
        return
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2, default=_jsonable)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
