"""How a resumed run (``warp-sphdem run --resume RUN``) picks up where its folder ends: the folder it needs,
the metric plugins built on the run's start rather than on the checkpoint, the frames already written fed
to them again, and the earlier ``summary.json`` whose wall time, resume count and list peaks carry on.
"""

from __future__ import annotations

import json
from pathlib import Path

from warp_sphdem.scene.config import SceneError

__all__ = ["check_resume_dir", "metrics_at_start", "replay_metrics", "previous_summary"]


def check_resume_dir(resume_dir: Path):
    """Raise ``SceneError`` (exit code 2) where ``resume_dir`` holds nothing to continue from."""
    if not (resume_dir / "scene.toml").exists() or not (resume_dir / "checkpoint.h5").exists():
        raise SceneError(f"--resume: {resume_dir} has no scene.toml and checkpoint.h5 to continue from")


def metrics_at_start(sim, path):
    """Metric plugins take their reference state when they are built (the settled surface, the column's
    width, the initial heights). A resumed run builds them on the run's start, not on the checkpoint: the
    checkpoint's constants (the fitted masses, radii, fixed flags) with the first frame's per-particle fields
    (positions, velocities, active flags) at t = 0, then puts the checkpoint's state back. Without a frame
    at step 0 (none written yet) they are built on the checkpoint."""
    from warp_sphdem.metrics.registry import make_metrics
    from warp_sphdem.io.frames import read_frames

    first = None
    if Path(path).exists():
        frames = read_frames(path)
        first = next(frames, None)
        frames.close()  # closes frames.h5 before the FrameWriter reopens it to append
    if first is None or first[1] != 0:
        return make_metrics(sim)
    saved = []
    t, step = sim.time, sim.step_count
    try:
        _put_frame(sim, first[2], saved)
        sim.time, sim.step_count = 0.0, 0
        return make_metrics(sim)
    finally:
        for arr, host in saved:
            arr.assign(host)
        sim.time, sim.step_count = t, step


def _put_frame(sim, frame: dict, saved: list):
    """Write a frame's per-particle fields into the simulation's arrays, appending (array, its old host copy)
    to ``saved`` for each array changed; a field the simulation lacks or whose shape does not fit stays."""
    from warp_sphdem.simulation import frame_array

    for ph, fields in frame.items():
        p = sim.phases.get(ph)
        if p is None:
            continue
        for name, a in fields.items():
            arr = frame_array(p, name)
            if arr is None:
                continue
            host = arr.numpy()
            if host.shape[1:] != a.shape[1:] or host.shape[0] < a.shape[0]:
                continue
            saved.append((arr, host.copy()))
            host[: a.shape[0]] = a
            arr.assign(host)


def replay_metrics(sim, metrics, path):
    """Feed the frames a resumed run already wrote to fresh metric plugins, so time series continue."""
    from warp_sphdem.io.frames import read_frames

    t, step = sim.time, sim.step_count
    try:
        for ft, fstep, fields in read_frames(path):
            sim.time, sim.step_count = ft, fstep
            for m in metrics:
                m.frame(sim, fields)
    finally:
        sim.time, sim.step_count = t, step


def previous_summary(out: Path):
    """The ``summary.json`` a resumed run's folder holds, or None."""
    path = out / "summary.json"
    return json.loads(path.read_text()) if path.exists() else None
