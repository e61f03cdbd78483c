"""The ``main`` group: the ground-collapse scene as ``warp-sphdem run`` runs it (outputs on), once in this
process with the time in the steps and in the outputs apart and a per-kernel profile, once end to end as a
separate ``warp-sphdem run`` process."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from warp_sphdem.bench.cases import solver_stats
from warp_sphdem.bench.results import ROOT
from warp_sphdem.bench.scenes import make_sim
from warp_sphdem.bench.timing import kernel_profile, sync


def main_job(bench, resolution: str, end_time: float, scene: str = "ground-collapse"):
    """Both main-job rows of ``scene`` at ``resolution`` over ``end_time`` simulated seconds."""
    bench.guarded(f"main-{scene}-{resolution}-steps", main_inprocess, bench, scene, resolution, end_time)
    bench.guarded(f"main-{scene}-{resolution}-cli", main_cli, bench, scene, resolution, end_time)


class _Outputs:
    """The outputs of a run at every frame (the fields, the metrics, ``frames.h5``), timed."""

    def __init__(self, sim, scene, folder: Path):
        from warp_sphdem.io.frames import FrameWriter
        from warp_sphdem.metrics.registry import make_metrics

        t0 = time.perf_counter()
        self.sim = sim
        self.metrics = make_metrics(sim)
        self.needs = set(scene.output.fields) | {n for m in self.metrics for n in getattr(m, "needs", ())}
        self.frames = FrameWriter(folder / "frames.h5", scene.scene.name)
        self.setup_s = time.perf_counter() - t0
        self.wall_s = 0.0

    def frame(self):
        t = time.perf_counter()
        sim = self.sim
        f = sim.frame_fields(sorted(self.needs))
        for m in self.metrics:
            m.frame(sim, f)
        keep = self.needs | {"active"}
        self.frames.write(sim.time, sim.step_count, {ph: {k: v for k, v in d.items() if k in keep}
                                                     for ph, d in f.items()})
        self.wall_s += time.perf_counter() - t


def _frame_intervals(sim, scene, outputs: _Outputs) -> list:
    """Runs to the scene's end a frame interval at a time, the outputs after each: [(wall s, steps)]."""
    per_frame = max(1, int(round(scene.time.output_interval / sim.dt)))
    outputs.frame()
    step_times = []
    while sim.time < scene.time.end - 0.5 * sim.dt:
        target = min(scene.time.end, (sim.step_count + per_frame - sim.step_count % per_frame) * sim.dt)
        t = time.perf_counter()
        sim.run_until(target)
        sync(sim.device)
        step_times.append((time.perf_counter() - t, per_frame))
        outputs.frame()
    return step_times


def _steady(sim, step_times: list, per_frame: int, out_s: float) -> dict:
    """The rates of the frame intervals after the first (which compiles and captures)."""
    first = step_times[0][0] if step_times else 0.0
    rest = step_times[1:]
    steady_steps = sum(k for _, k in rest)
    steady_wall = sum(w for w, _ in rest)
    if not steady_steps:
        return dict(particle_steps_per_s=None, wall_s_per_sim_s=None, wall_s_per_sim_s_with_outputs=None,
                    first_frame_interval_s=first, compile_capture_s=None)
    step_s = steady_wall / steady_steps
    n = sum(sim.particle_counts().values())
    return dict(particle_steps_per_s=n / step_s, wall_s_per_sim_s=steady_wall / (steady_steps * sim.dt),
                wall_s_per_sim_s_with_outputs=steady_wall / (steady_steps * sim.dt) + out_s / sim.time,
                first_frame_interval_s=first, compile_capture_s=max(0.0, first - per_frame * step_s))


def main_inprocess(bench, scene, resolution, end_time):
    """The run loop of ``warp-sphdem run`` (frames at the scene's output interval, the metrics, the
    guard at its interval, a checkpoint at the end) with the time in the steps and in the outputs apart."""
    from warp_sphdem.io.checkpoint import save_checkpoint
    from warp_sphdem.scene.loading import load_scene

    name = f"main-{scene}-{resolution}-steps"
    tmp = Path(tempfile.mkdtemp(prefix="bench-main-"))
    try:
        t0 = time.perf_counter()
        sc = load_scene(scene, resolution=resolution, gpu=bench.gpu, end_time=end_time).scene
        t_load = time.perf_counter() - t0
        t0 = time.perf_counter()
        sim = make_sim(sc, bench.device, bench.numbering)
        t_sim = time.perf_counter() - t0
        outputs = _Outputs(sim, sc, tmp)
        step_times = _frame_intervals(sim, sc, outputs)
        t = time.perf_counter()
        save_checkpoint(sim, tmp / "checkpoint.h5")
        ck = time.perf_counter() - t
        per_frame = max(1, int(round(sc.time.output_interval / sim.dt)))
        out_s, steps_wall = outputs.wall_s, sum(w for w, _ in step_times)
        n = sum(sim.particle_counts().values())
        st = _steady(sim, step_times, per_frame, out_s)
        row = dict(name=name, scene=scene, resolution=resolution, particles=int(n),
                   particle_counts=sim.particle_counts(), dt=sim.dt, dem_substeps=sim.substeps,
                   end_time_s=sc.time.end, steps=sim.step_count, frames=outputs.frames.count,
                   particle_steps_per_s=st["particle_steps_per_s"],
                   bytes_per_particle=sim.device_bytes() / max(n, 1),
                   wall_s_per_sim_s=st["wall_s_per_sim_s"],
                   wall_s_per_sim_s_with_outputs=st["wall_s_per_sim_s_with_outputs"],
                   load_scene_s=t_load, setup_s=t_sim, metrics_setup_s=outputs.setup_s,
                   first_frame_interval_s=st["first_frame_interval_s"], compile_capture_s=st["compile_capture_s"],
                   steps_wall_s=steps_wall, output_wall_s=out_s,
                   output_s_per_frame=out_s / max(outputs.frames.count, 1), checkpoint_s=ck,
                   frames_h5_bytes=(tmp / "frames.h5").stat().st_size,
                   total_wall_s=t_load + t_sim + outputs.setup_s + steps_wall + out_s + ck,
                   graph=bool(sim.use_graph))
        row.update(solver_stats(sim))
        if bench.gpu:
            row["kernel_profile"] = kernel_profile(sim, 2)
        del sim
        bench.add(row)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main_cli(bench, scene, resolution, end_time):
    """``warp-sphdem run`` of the same scene as a separate process, timed from outside and by its summary."""
    name = f"main-{scene}-{resolution}-cli"
    tmp = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    try:
        cmd = [sys.executable, "-m", "warp_sphdem", "run", scene, "--resolution", resolution, "--end-time",
               f"{end_time:g}", "--device", str(bench.device), "--out", str(tmp / "run"), "--quiet"]
        if bench.numbering != "cell":
            cmd += ["--set", f'scene.numbering="{bench.numbering}"']
        env = dict(os.environ)
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(tmp))
        wall = time.perf_counter() - t0
        summ = {}
        if (tmp / "run" / "summary.json").exists():
            summ = json.loads((tmp / "run" / "summary.json").read_text())
        n = sum((summ.get("particles") or {}).values())
        run_wall = summ.get("wall_time")
        sim_t = summ.get("sim_time") or 0.0
        row = dict(name=name, scene=scene, resolution=resolution, particles=int(n), exit_code=p.returncode,
                   command="warp-sphdem " + " ".join(cmd[3:]), process_wall_s=wall, run_loop_wall_s=run_wall,
                   outside_run_loop_s=wall - run_wall if run_wall else None, sim_time_s=sim_t,
                   steps=summ.get("steps"), frames=summ.get("frames"),
                   end_to_end_wall_s_per_sim_s=wall / sim_t if sim_t else None,
                   # the run loop of `warp-sphdem run`: steps, guard checks, frames and metrics
                   wall_s_per_sim_s=run_wall / sim_t if (run_wall and sim_t) else None,
                   particle_steps_per_s=summ.get("particle_steps_per_s"),
                   bytes_per_particle=(summ.get("device_bytes") or 0) / max(n, 1) if n else None,
                   kernel_cache="warm: compiled by the in-process case before it",
                   status=summ.get("status"), stderr_tail=p.stderr[-400:] if p.returncode else "")
        bench.add(row)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
