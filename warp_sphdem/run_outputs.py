"""What a run writes at each output frame, written while the next steps run.

At a frame the fields are copied to the host (this synchronises with the device); the metrics' frames,
``frames.h5``, the USD stage and the progress line are then written by one worker thread while the main
thread goes on launching steps. One frame is in flight at most: the next frame, a checkpoint, the end of the
run and every stop wait for it first (:meth:`FrameOutputs.drain`), so ``frames.h5`` always holds every frame
up to the last checkpoint, memory stays bounded, and an error in the outputs surfaces at the next frame at
the latest. The metrics read only the frame's own fields and the time and step it was taken at (a resumed
run replays them from ``frames.h5``), never the live state, so writing them late changes nothing they
record.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from warp_sphdem.run_report import Progress
from warp_sphdem.run_resume import replay_metrics

__all__ = ["FrameOutputs", "FrameClock"]


class FrameClock:
    """The simulation as a metric sees it at one frame: its ``time`` and ``step_count`` fixed at the frame,
    everything else (scene, model, constants) read through from the simulation."""

    def __init__(self, sim):
        self._sim = sim
        self.time = float(sim.time)
        self.step_count = int(sim.step_count)

    def __getattr__(self, name):
        return getattr(self._sim, name)


class FrameOutputs:
    """frames.h5 (the fields the scene lists and those its metrics read, so a resumed run can replay them),
    the metrics' frames, the USD stage and the progress line."""

    def __init__(self, sim, metrics, needs, out: Path, resumed: bool, quiet: bool):
        from warp_sphdem.io.frames import FrameWriter

        scene = sim.scene
        self.metrics, self.needs, self.keep = metrics, needs, needs | {"active"}
        self.frames = FrameWriter(out / "frames.h5", scene.scene.name, append=resumed)
        if resumed and metrics:
            replay_metrics(sim, metrics, out / "frames.h5")
        self.usd = None
        if scene.output.usd:
            from warp_sphdem.io.usd import UsdWriter

            self.usd = UsdWriter(out / "scene.usdc", sim, append=resumed)
        self.per_frame = max(1, int(round(scene.time.output_interval / sim.dt)))
        self.prog = Progress(scene.time.end, not quiet)
        # on the CPU a host read aliases the state the next steps overwrite: the frame keeps its own copy
        self._copy = not sim.device.is_cuda
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="frame-outputs")
        self._pending = None

    def frame(self, s):
        f = s.frame_fields(sorted(self.needs))
        if self._copy:
            f = {ph: {k: np.array(v, copy=True) for k, v in d.items()} for ph, d in f.items()}
        clock = FrameClock(s)
        self.drain()
        self._pending = self._pool.submit(self._write, clock, f)

    def _write(self, s, f):
        for m in self.metrics:
            m.frame(s, f)
        self.frames.write(s.time, s.step_count, {ph: {k: v for k, v in d.items() if k in self.keep}
                                                 for ph, d in f.items()})
        if self.usd is not None:
            self.usd.write(s.time, f)
        self.prog.update(s.time)

    def drain(self):
        """Wait for the frame in flight; re-raises its error."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    @property
    def count(self) -> int:
        """Frames in ``frames.h5`` (after the one in flight)."""
        self.drain()
        return self.frames.count

    def close(self):
        try:
            self.drain()
        finally:
            self._pool.shutdown(wait=True)
            self.prog.close()
            if self.usd is not None:
                self.usd.close()
