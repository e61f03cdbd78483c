"""The run driver behind ``warp-sphdem run``: scene to output folder.

Everything that can be wrong with the input is checked before the output folder is created, so bad
input leaves nothing behind (exit code 2). A run that diverges saves its last good state as
``last_good.h5`` and exits with code 3.
"""

from __future__ import annotations

import shutil
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import warp as wp

from warp_sphdem.scene.config import SceneError

from warp_sphdem.scene.config import to_dict
from warp_sphdem.scene.loading import load_scene
from warp_sphdem.scene.tomlw import dumps

__all__ = ["RunOptions", "run", "RunResult"]


@dataclass
class RunOptions:
    scene: str
    device: str | None = None
    out: str | None = None
    end_time: float | None = None
    resolution: str = "auto"
    overrides: tuple = ()
    quiet: bool = False
    usd: bool = False
    resume: str | None = None


@dataclass
class RunResult:
    out_dir: Path
    summary: dict
    exit_code: int


class Progress:
    """One-line progress (elapsed, simulated time, ETA) on a terminal; silent otherwise."""

    def __init__(self, t_end: float, enabled: bool):
        self.t_end = t_end
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = _time.perf_counter()
        self.last = 0.0

    def update(self, t: float, force=False):
        if not self.enabled:
            return
        now = _time.perf_counter()
        if not force and now - self.last < 0.2:
            return
        self.last = now
        el = now - self.t0
        frac = min(1.0, t / self.t_end) if self.t_end > 0 else 1.0
        eta = el * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] t = {t:.4f}/{self.t_end:.4f} s  elapsed {el:6.1f} s  ETA {eta:6.1f} s ")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")


def resolve_device(name: str | None) -> str:
    from warp_sphdem.simulation import default_device

    if name is None:
        return default_device()
    if name == "cpu":
        return "cpu"
    if name == "cuda" or name.startswith("cuda:"):
        n = wp.get_cuda_device_count()
        idx = 0 if name == "cuda" else name.split(":", 1)[1]
        try:
            idx = int(idx)
        except ValueError:
            raise SceneError(f"--device: '{name}' is not a device; allowed: cpu, cuda, cuda:N") from None
        if idx >= n or idx < 0:
            have = ", ".join(["cpu"] + [f"cuda:{i}" for i in range(n)])
            raise SceneError(f"--device: '{name}' is not available here; allowed: {have}")
        return f"cuda:{idx}"
    raise SceneError(f"--device: '{name}' is not a device; allowed: cpu, cuda, cuda:N")


def _say(opts: RunOptions, msg: str):
    if not opts.quiet:
        print(msg, flush=True)


def run(opts: RunOptions) -> RunResult:
    from warp_sphdem.metrics.registry import make_metrics
    from warp_sphdem.simulation import Simulation

    device = resolve_device(opts.device)
    gpu = device.startswith("cuda")
    resume_dir = Path(opts.resume) if opts.resume else None
    if resume_dir is not None:
        if not (resume_dir / "scene.toml").exists() or not (resume_dir / "checkpoint.h5").exists():
            raise SceneError(f"--resume: {resume_dir} has no scene.toml and checkpoint.h5 to continue from")
        loaded = load_scene(str(resume_dir / "scene.toml"), resolution="auto", overrides=list(opts.overrides),
                            gpu=gpu, end_time=opts.end_time)
    else:
        loaded = load_scene(opts.scene, resolution=opts.resolution, overrides=list(opts.overrides), gpu=gpu,
                            end_time=opts.end_time)
    scene = loaded.scene
    if opts.usd:
        scene.output.usd = True
    where = "GPU" if gpu else "CPU"
    _say(opts, f"warp-sphdem: scene '{scene.scene.name}', device {device} ({where})"
               + (f", resolution '{scene.preset}'" + (" (auto)" if opts.resolution == "auto" and not resume_dir else "")
                  if scene.preset else ""))
    # the simulation only logs warnings: they go to stderr even with --quiet
    # a resumed run restores the settled bed from its checkpoint: no second pre-settle
    sim = Simulation(scene, device, log=lambda m: print(f"warp-sphdem: {m}", file=sys.stderr, flush=True),
                     presettle=resume_dir is None)
    if resume_dir is None:
        metrics = make_metrics(sim)
    else:
        from warp_sphdem.io.checkpoint import restore_checkpoint

        restore_checkpoint(sim, resume_dir / "checkpoint.h5")
        metrics = _metrics_at_start(sim, resume_dir / "frames.h5")
    needs = set(scene.output.fields) | {n for m in metrics for n in getattr(m, "needs", ())}
    counts = sim.particle_counts()
    _say(opts, "particles: " + ", ".join(f"{k} {v}" for k, v in counts.items())
         + f"; dt = {sim.dt:.3g} s" + (f", {sim.substeps} DEM sub-steps" if sim.substeps > 1 else ""))

    # -- input is good: now the output folder
    if resume_dir is not None:
        out = resume_dir
    else:
        out = Path(opts.out) if opts.out else Path("runs") / f"{scene.scene.name}-{_time.strftime('%Y%m%d-%H%M%S')}"
        if out.exists() and any(out.iterdir()):
            raise SceneError(f"--out: {out} exists and is not empty; choose another folder or --resume it")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _run_in(opts, sim, metrics, needs, out, resume_dir, device)
    except KeyboardInterrupt:
        raise
    except BaseException:
        if created and resume_dir is None and not (out / "summary.json").exists() and not (out / "last_good.h5").exists():
            shutil.rmtree(out, ignore_errors=True)
        raise


def _metrics_at_start(sim, path):
    """Metric plugins take their reference state when they are built (the settled surface, the column's
    width, the initial heights). A resumed run builds them on the run's start, not on the checkpoint: the
    checkpoint's constants (the fitted masses, radii, fixed flags) with the first frame's per-particle fields
    (positions, velocities, active flags) at t = 0, then puts the checkpoint's state back. Without a frame
    at step 0 (none written yet) they are built on the checkpoint."""
    from warp_sphdem.metrics.registry import make_metrics
    from warp_sphdem.io.frames import read_frames
    from warp_sphdem.simulation import frame_array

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
        for ph, fields in first[2].items():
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
        sim.time, sim.step_count = 0.0, 0
        return make_metrics(sim)
    finally:
        for arr, host in saved:
            arr.assign(host)
        sim.time, sim.step_count = t, step


def _replay_metrics(sim, metrics, path):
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


def _run_in(opts, sim, metrics, needs, out, resume_dir, device):
    from warp_sphdem.io.checkpoint import Snapshot
    from warp_sphdem.io.checkpoint import prune_frames
    from warp_sphdem.io.checkpoint import restore_checkpoint
    from warp_sphdem.io.checkpoint import save_checkpoint
    from warp_sphdem.io.frames import FrameWriter
    from warp_sphdem.io.frames import write_json_atomic
    from warp_sphdem.solvers.dem import ContactOverflow
    from warp_sphdem.simulation import Diverged

    scene = sim.scene
    t_cfg = scene.time
    usd = None
    if resume_dir is None:
        (out / "scene.toml").write_text(dumps(to_dict(scene)))
    else:
        # the checkpoint was loaded before the metrics were built (run, _metrics_at_start)
        _say(opts, f"resumed from t = {sim.time:.6g} s (step {sim.step_count})")
        prune_frames(out / "frames.h5", sim.step_count, log=lambda m: _say(opts, m))
    frames = FrameWriter(out / "frames.h5", scene.scene.name, append=resume_dir is not None)
    if resume_dir is not None and metrics:
        _replay_metrics(sim, metrics, out / "frames.h5")
    if scene.output.usd:
        from warp_sphdem.io.usd import UsdWriter

        usd = UsdWriter(out / "scene.usdc", sim, append=resume_dir is not None)
    per_frame = max(1, int(round(t_cfg.output_interval / sim.dt)))
    prog = Progress(t_cfg.end, not opts.quiet)

    def on_frame(s):
        f = s.frame_fields(sorted(needs))
        for m in metrics:
            m.frame(s, f)
        keep = needs | {"active"}  # what the metrics read is stored too, so a resumed run can replay it
        frames.write(s.time, s.step_count, {ph: {k: v for k, v in d.items() if k in keep} for ph, d in f.items()})
        if usd is not None:
            usd.write(s.time, f)
        prog.update(s.time)

    ck_every = 0
    if t_cfg.checkpoint_interval > 0:
        ck_every = max(1, int(round(t_cfg.checkpoint_interval / sim.dt)))
    snap = Snapshot(sim)
    status = "completed"
    exit_code = 0
    message = ""
    if resume_dir is None or frames.count == 0:
        on_frame(sim)
    try:
        t_end = t_cfg.end
        while sim.time < t_end - 0.5 * sim.dt:
            # advance to the next frame or checkpoint, whichever comes first
            n_next = per_frame - sim.step_count % per_frame
            if ck_every:
                n_next = min(n_next, ck_every - sim.step_count % ck_every)
            target = min(t_end, (sim.step_count + n_next) * sim.dt)
            sim.run_until(target, on_frame=on_frame, frame_every=per_frame, on_guard=lambda s: snap.take())
            if ck_every and sim.step_count % ck_every == 0:
                save_checkpoint(sim, out / "checkpoint.h5")
        if sim.step_count % per_frame != 0:
            on_frame(sim)
        if ck_every or resume_dir is not None:
            save_checkpoint(sim, out / "checkpoint.h5")
    except (Diverged, ContactOverflow) as e:
        # a list overflow found mid-run is not bad input (the set-up passed): the run stops as a diverged
        # one does, with its last good state and summary, and the message names the key to raise
        status = "diverged" if isinstance(e, Diverged) else "overflow"
        exit_code = 3
        message = str(e)
        snap.save(out / "last_good.h5")
    prog.close()
    if usd is not None:
        usd.close()
    wall = sim.wall_time
    steps = sim.step_count
    total_particles = sum(sim.particle_counts().values())
    res = {}
    for m in metrics:
        res.update(m.result(sim))
    summary = {
        "scene": scene.scene.name,
        "status": status,
        "message": message,
        "device": str(device),
        "device_name": sim.device.name if hasattr(sim.device, "name") else str(device),
        "warp_version": wp.__version__,
        "resolution": scene.preset,
        "particles": sim.particle_counts(),
        "modules": scene.modules.active(),
        "steps": steps,
        "dt": sim.dt,
        "dem_substeps": sim.substeps,
        "sim_time": sim.time,
        "wall_time": wall,
        "particle_steps_per_s": (total_particles * steps / wall) if wall > 0 else 0.0,
        "device_bytes": sim.device_bytes(),
        "frames": frames.count,
        "solver_stats": sim.stats(),
        "metrics": res,
    }
    if resume_dir is not None and (out / "summary.json").exists():
        import json

        prev = json.loads((out / "summary.json").read_text())
        summary["wall_time"] = wall + float(prev.get("wall_time", 0.0))
        summary["resumed"] = int(prev.get("resumed", 0)) + 1
    write_json_atomic(out / "summary.json", summary)
    if exit_code == 3:
        print(f"warp-sphdem: {message}; last good state saved to {out / 'last_good.h5'}", file=sys.stderr)
    else:
        _say(opts, f"done: {steps} steps, t = {sim.time:.4g} s in {wall:.2f} s wall; outputs in {out}")
    return RunResult(out_dir=out, summary=summary, exit_code=exit_code)
