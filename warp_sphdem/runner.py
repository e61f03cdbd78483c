"""The run driver behind ``warp-sphdem run``: scene to output folder.

Everything that can be wrong with the input is checked before the output folder is created, so bad
input leaves nothing behind (exit code 2). A run that diverges, or whose neighbour list overflows, saves
its last good state as ``last_good.h5`` and exits with code 3; one that fails so during set-up (the dry
pre-settle, before t = 0) has no state to save and writes nothing, and says so.

At its end a completed run writes ``checkpoint.h5`` (``time.final_checkpoint``, on by default;
``time.checkpoint_interval`` adds periodic ones), so ``warp-sphdem run --resume RUN --end-time T`` extends
it, and prints the scene's key results and the commands that show them (not with ``--quiet``).

Run warnings (``summary.json``'s ``warnings``, printed to stderr at the end; the status stays
"completed"): a PPE solve that ended unconverged (``cg_unconverged_steps`` > 0 in the water solver's
statistics), and a neighbour list that reached 90 % of its capacity (the DEM contact list against
``soil.contact_capacity``, the water list against ``water.neighbor_capacity``; their longest list is
sampled at every output frame), and a ``water.ppe_tolerance`` below the float32 floor of the pressure
solve (``PPE_FLOAT32_FLOOR``). With ``time.stop_on_warning`` the first frame where one holds stops the
run instead (status "stopped", exit 3, the state of that frame in ``last_good.h5``).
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

__all__ = ["RunOptions", "run", "RunResult", "LIST_FILL_WARN", "PPE_FLOAT32_FLOOR"]

# fraction of a neighbour list's capacity at which the run warns: a list this full is one denser packing
# or one faster compression away from the overflow that stops a run
LIST_FILL_WARN = 0.9

# float32 pressure solves: the true relative residual |b - K p| / |b| stays near 2e-6 however far the
# CG's recursive residual falls (docs/extremes.md); a tolerance below this floor is warned of
PPE_FLOAT32_FLOOR = 1e-6

# the list each solver's list_fill() measures, named by the scene key that sets its capacity
_LIST_KEYS = {"soil": "soil.contact_capacity", "water": "water.neighbor_capacity"}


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
    from warp_sphdem.simulation import Diverged
    from warp_sphdem.solvers.dem import ContactOverflow

    try:
        sim = Simulation(scene, device, log=lambda m: print(f"warp-sphdem: {m}", file=sys.stderr, flush=True),
                         presettle=resume_dir is None)
    except (Diverged, ContactOverflow) as e:
        # set-up itself simulates (the dry pre-settle): a failure there is a stopped run (exit 3), not bad
        # input, but there is no simulated state of the run yet, so nothing is written
        status = "diverged" if isinstance(e, Diverged) else "overflow"
        print(f"warp-sphdem: {e}; the run stopped during set-up (before t = 0): no state to save, nothing "
              f"written", file=sys.stderr, flush=True)
        return RunResult(out_dir=None, summary={"scene": scene.scene.name, "status": status, "message": str(e),
                                                "warnings": []}, exit_code=3)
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
    watch = RunWatch(sim)
    prev = None
    if resume_dir is not None and (out / "summary.json").exists():
        import json

        prev = json.loads((out / "summary.json").read_text())
        watch.seed(prev.get("list_fill_max", {}))  # the peaks seen before the resume point stay reported
    status = "completed"
    exit_code = 0
    message = ""
    try:
        if resume_dir is None or frames.count == 0:
            on_frame(sim)
            watch.observe(sim)
        t_end = t_cfg.end
        while sim.time < t_end - 0.5 * sim.dt:
            # advance to the next frame or checkpoint, whichever comes first
            n_next = per_frame - sim.step_count % per_frame
            if ck_every:
                n_next = min(n_next, ck_every - sim.step_count % ck_every)
            target = min(t_end, (sim.step_count + n_next) * sim.dt)
            sim.run_until(target, on_frame=on_frame, frame_every=per_frame, on_guard=lambda s: snap.take())
            if sim.step_count % per_frame == 0:
                watch.observe(sim)
                if t_cfg.stop_on_warning and watch.warnings():
                    raise WarningStop(f"time.stop_on_warning: stopped at step {sim.step_count} (t = "
                                      f"{sim.time:.6g} s): {watch.warnings()[0]}")
            if ck_every and sim.step_count % ck_every == 0:
                save_checkpoint(sim, out / "checkpoint.h5")
        if sim.step_count % per_frame != 0:
            on_frame(sim)
        watch.observe(sim)
        if t_cfg.stop_on_warning and watch.warnings():
            raise WarningStop(f"time.stop_on_warning: stopped at step {sim.step_count} (t = {sim.time:.6g} s): "
                              f"{watch.warnings()[0]}")
        if t_cfg.final_checkpoint or ck_every or resume_dir is not None:
            save_checkpoint(sim, out / "checkpoint.h5")
    except (Diverged, ContactOverflow, WarningStop) as e:
        # a list overflow found mid-run is not bad input (the set-up passed): the run stops as a diverged
        # one does, with its last good state and summary, and the message names the key to raise
        status = "stopped"
        if isinstance(e, Diverged):
            status = "diverged"
        elif isinstance(e, ContactOverflow):
            status = "overflow"
        exit_code = 3
        message = str(e)
        if isinstance(e, WarningStop):
            snap.take()  # the frame it stopped at passed the guard: its state is good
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
    # the PPE counts travel with the checkpoint and the list peaks with summary.json: a resumed run's
    # warnings cover the whole run
    warnings = watch.warnings()
    summary = {
        "scene": scene.scene.name,
        "status": status,
        "message": message,
        "warnings": warnings,
        "device": str(device),
        "device_name": sim.device.name,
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
        "list_fill_max": watch.fill_report(),
        "metrics": res,
    }
    if prev is not None:
        summary["wall_time"] = wall + float(prev.get("wall_time", 0.0))
        summary["resumed"] = int(prev.get("resumed", 0)) + 1
    write_json_atomic(out / "summary.json", summary)
    if exit_code == 3:
        print(f"warp-sphdem: {message}; last good state saved to {out / 'last_good.h5'}", file=sys.stderr)
    else:
        for w in warnings:
            print(f"warp-sphdem: warning: {w}", file=sys.stderr, flush=True)
        _say(opts, f"done: {steps} steps, t = {sim.time:.4g} s in {wall:.2f} s wall; outputs in {out}")
        if not opts.quiet:
            lines = key_results(scene.scene.metrics, res)
            if lines:
                print("results:\n" + "\n".join(f"  {line}" for line in lines), flush=True)
            print(f"show them:  warp-sphdem render {out}       (PNG cross-sections)\n"
                  f"            warp-sphdem export-usd {out}   (a USD stage of the frames)\n"
                  f"extend it:  warp-sphdem run --resume {out} --end-time T", flush=True)
    return RunResult(out_dir=out, summary=summary, exit_code=exit_code)


class WarningStop(RuntimeError):
    """A run warning held with ``time.stop_on_warning`` on."""


class RunWatch:
    """The run warnings: PPE solves that ended unconverged (the water solver's cumulative
    ``cg_unconverged_steps``, which travels with a checkpoint) and the longest neighbour list of each solver
    that has one (``list_fill()``), sampled at each output frame against ``LIST_FILL_WARN`` of its capacity."""

    def __init__(self, sim):
        self.sim = sim
        self.fill = {}  # solver name -> [longest list seen, capacity, step, time]

    def observe(self, sim):
        for name, s in sim.solvers.items():
            fill = s.list_fill()
            if fill is None:
                continue
            n, cap = fill
            cur = self.fill.get(name)
            if cur is None or n > cur[0]:
                self.fill[name] = [int(n), int(cap), int(sim.step_count), float(sim.time)]
            else:
                cur[1] = int(cap)  # the capacity of this run (a resumed run may set another)

    def seed(self, report: dict):
        """Start from the peaks of an earlier :meth:`fill_report` (a resumed run's summary.json)."""
        names = {v: k for k, v in _LIST_KEYS.items()}
        for key, r in report.items():
            try:
                self.fill[names.get(key, key)] = [int(r["longest"]), int(r["capacity"]), -1, float(r["time"])]
            except (KeyError, TypeError, ValueError):
                continue

    def fill_report(self) -> dict:
        return {_LIST_KEYS.get(k, k): {"longest": v[0], "capacity": v[1], "fraction": v[0] / v[1] if v[1] else 0.0,
                                       "time": v[3]} for k, v in self.fill.items()}

    def warnings(self) -> list:
        out = []
        water = self.sim.solvers.get("water")
        st = water.stats() if water is not None else {}
        bad = int(st.get("cg_unconverged_steps", 0) or 0)
        if bad:
            out.append(f"PPE: {bad} of {st.get('ppe_steps', 0)} pressure solves ended unconverged (relative "
                       f"residual up to {st.get('cg_residual_rel_max', float('nan')):.3g} against "
                       f"water.ppe_tolerance = {st.get('cg_tolerance', float('nan')):.3g}, at "
                       f"water.ppe_max_iterations = {self.sim.scene.water.ppe_max_iterations}): the pressure, "
                       f"hence the flow, is not resolved to the tolerance; raise water.ppe_max_iterations or "
                       f"water.ppe_tolerance")
        tol = float(self.sim.scene.water.ppe_tolerance) if water is not None else 1.0
        if tol < PPE_FLOAT32_FLOOR:
            out.append(f"water.ppe_tolerance: {tol:.3g} is below the float32 floor of the pressure solve (true "
                       f"relative residual about {PPE_FLOAT32_FLOOR:g} and above): the solves stop on a recursive "
                       f"residual the true one does not reach, at more iterations than {PPE_FLOAT32_FLOOR:g} takes "
                       f"for the same pressure")
        for name, (n, cap, step, t) in self.fill.items():
            if cap and n >= LIST_FILL_WARN * cap:
                key = _LIST_KEYS.get(name, name)
                out.append(f"{key}: a neighbour list held {n} of {cap} entries ({100.0 * n / cap:.0f} %, "
                           f"warned from {100 * LIST_FILL_WARN:.0f} %) at t = {t:.6g} s; a denser packing "
                           f"overflows it and stops the run: raise {key}")
        return out


def _fmt(v, unit="", scale=1.0, digits=3):
    if v is None:
        return "n/a"
    if isinstance(v, (list, tuple)):
        v = v[-1][1] if v and isinstance(v[-1], (list, tuple)) else (v[-1] if v else None)
        if v is None:
            return "n/a"
    return f"{float(v) * scale:.{digits}g}{(' ' + unit) if unit else ''}"


def _last(series):
    return series[-1][1] if series else None


# the key results printed at the end of a run, per metric plugin: (label, value of the result dict)
KEY_RESULTS = {
    "ground_collapse": [
        ("soil discharged", lambda r: f"{_fmt(r.get('discharged_soil_final_kg'), 'g', 1e3)} of "
                                      f"{_fmt(r.get('initial_soil_kg'), 'g', 1e3)}"),
        ("water discharged", lambda r: f"{_fmt(r.get('discharged_water_final_kg'), 'g', 1e3)} of "
                                       f"{_fmt(r.get('initial_water_kg'), 'g', 1e3)}"),
        ("cavity width", lambda r: f"{_fmt(_last(r.get('cavity_width_m')), 'mm', 1e3)} at the end, "
                                   f"{_fmt(r.get('cavity_width_max_m'), 'mm', 1e3)} at most"),
        ("cavity roof height", lambda r: f"{_fmt(_last(r.get('cavity_roof_m')), 'mm', 1e3)} above the floor"),
        ("surface settlement", lambda r: _fmt(r.get("surface_settlement_final_m"), "mm", 1e3)),
        ("roof collapses", lambda r: str(r.get("roof_collapse_count", 0))),
    ],
    "discharge": [
        ("discharged", lambda r: f"{_fmt(r.get('discharged_mass_kg'), 'g', 1e3)} of "
                                 f"{_fmt(r.get('initial_mass_kg'), 'g', 1e3)}"),
        ("mean flow rate", lambda r: _fmt(r.get("mean_flow_rate_kg_s"), "g/s", 1e3)),
    ],
    "restitution": [("restitution", lambda r: f"{_fmt(r.get('restitution_measured'))} measured, "
                                              f"{_fmt(r.get('restitution_set'))} set")],
    "free_fall": [("position error", lambda r: _fmt(r.get("max_position_error_m"), "m"))],
    "angle_of_repose": [("angle of repose", lambda r: _fmt(r.get("angle_of_repose_deg"), "deg")),
                        ("heap", lambda r: f"{_fmt(r.get('heap_height_m'), 'mm', 1e3)} high, "
                                           f"{_fmt(r.get('heap_diameter_m'), 'mm', 1e3)} wide")],
    "column_shape": [("column height / at lift", lambda r: _fmt(r.get("final_height_ratio"))),
                     ("column radius / at lift", lambda r: _fmt(r.get("final_radius_ratio")))],
    "outlet_motion": [("sinking reach", lambda r: _fmt(r.get("sinking_reach_max_m"), "mm", 1e3))],
    "cohesion": [("cohesion", lambda r: (f"kappa {_fmt(r.get('kappa'))}, Bond number {_fmt(r.get('bond_number'))}"
                                         if r.get("cohesion") else "off"))],
    "dam_break": [("front error vs Martin & Moyce", lambda r: f"rms {_fmt(r.get('front_rms_error'))}, max "
                                                              f"{_fmt(r.get('front_max_error'))} (x / a)"),
                  ("front at the end", lambda r: f"x / a = {_fmt(_last(r.get('front')))}")],
    "hydrostatic": [("bottom pressure", lambda r: f"{_fmt(r.get('bottom_pressure_pa'), 'Pa')} (exact "
                                                  f"{_fmt(r.get('bottom_pressure_exact_pa'), 'Pa')}, error "
                                                  f"{_fmt(r.get('bottom_pressure_rel_error'), '%', 100)})"),
                    ("spurious speed / sqrt(g H)", lambda r: _fmt(r.get("spurious_velocity_rel")))],
    "settling": [("terminal velocity", lambda r: f"{_fmt(r.get('terminal_velocity'), 'm/s')} (reference "
                                                 f"{_fmt(r.get('terminal_velocity_reference'), 'm/s')})")],
    "permeameter": [("flux / Ergun - 1", lambda r: ", ".join(_fmt(v) for v in (r.get("flux_rel_error") or []))
                     or "n/a"),
                    ("bed porosity", lambda r: _fmt(r.get("porosity_bed_measured")))],
}
# water metrics all report the pressure solve and the volume
_WATER = [("PPE iterations", lambda r: f"{_fmt(r.get('cg_iterations_mean'))} mean, "
                                       f"{r.get('cg_iterations_max', 'n/a')} max"),
          ("volume drift", lambda r: _fmt(r.get("volume_drift_rel"), "%", 100))]
KEY_RESULTS["dam_break"] += _WATER
KEY_RESULTS["hydrostatic"] += _WATER


def key_results(metric_names, res: dict) -> list:
    """``label: value`` lines of the scene's main results (summary.json's ``metrics``)."""
    lines = []
    for name in metric_names:
        if name == "discharge" and "ground_collapse" in metric_names:
            continue  # ground_collapse reports the soil discharged, and the water beside it
        for label, get in KEY_RESULTS.get(name, ()):
            try:
                lines.append(f"{label}: {get(res)}")
            except (TypeError, ValueError, KeyError, IndexError):
                lines.append(f"{label}: n/a")
    return lines
