"""One scene across several MPI ranks (``mpiexec -n N warp-sphdem run``), on CPU ranks.

Every case runs ``mpiexec`` as a subprocess with a timeout. They compare a multi-rank run with the one-rank
run of the same scene: the particle count of every frame and the number still active (nothing lost or
doubled when a particle migrates or retires), the total mass (exact: the masses are constants of the
model, every rank builds the same ones, and a rank never creates or drops a particle), and the positions
within a stated tolerance.

Tolerance. On several ranks a rank rebuilds its Verlet list when a ghost appears or a particle new to it
arrives, at other steps than the one rank does; a rebuild lists a particle's partners in a new order, and the
float32 sum of its contact forces then rounds differently (about 1e-7 relative). Nothing else differs:
each rank integrates its own particles with the same kernels, and the ghosts it reads are the owners'
values. Dense granular flow is chaotic, so that rounding grows: in ground-collapse-dry at ci with the
outlet opened at 0.01 s, the largest position difference is 3e-8 m at 0.04 s and 6e-5 m at 0.1 s on 2 and
4 ranks. The cases therefore stop at 0.1 s and allow 0.05 grain diameters (5e-4 m at ci, eight times the
measured difference); later, a chaotic flow keeps only statistical agreement (the discharged mass at
0.8 s differs by about 3 %, as two one-rank runs of slightly different packings do). The discharged mass
up to 0.1 s, a count of retired grains times their masses, agrees exactly.

Water (dam-break and ground-collapse at ci): the ranks solve the PPE by Jacobi-CG (or, where the scene's PPE
uses the multigrid, CG with a rank-local cycle) on their devices in float32 with the dot products summed in
float64 over rows and ranks, where one rank sums them in float32 blocks; both stop at |r| <= 1e-6 |b|, so
the pressures differ within that tolerance and the iteration counts by at most one. The flow is not
chaotic: the positions differ by 7.5e-9 m at 0.05 s and 1.2e-6 m at 0.15 s on 2 and 4 ranks (the spacing is
7.1e-3 m). The case runs to 0.05 s and allows 1e-5 m (0.14 % of the spacing) and 1e-5 relative in the
volume.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import cuda_available

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")

try:
    import mpi4py  # noqa: F401

    HAVE_MPI4PY = True
except ImportError:
    HAVE_MPI4PY = False

pytestmark = pytest.mark.skipif(MPIEXEC is None or not HAVE_MPI4PY,
                                reason="needs mpiexec and mpi4py: pip install '.[mpi]'")

SCENE = ["ground-collapse-dry", "--resolution", "ci", "--set", "domain.outlet.open_time=0.01"]
END = "0.1"
DIAMETER = 0.01  # m, the grain at ci
TOL = 0.05 * DIAMETER


def _env(extra=None):
    path = os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    env = dict(os.environ, PYTHONPATH=path, PYTHONUNBUFFERED="1")
    env.update(extra or {})
    return env


def mpirun(n: int, args: list, timeout: float = 180, extra_env=None) -> subprocess.CompletedProcess:
    cmd = [MPIEXEC, "-n", str(n), sys.executable] + [str(a) for a in args]
    r = subprocess.run(cmd, cwd=ROOT, env=_env(extra_env), capture_output=True, text=True, timeout=timeout)
    return r


def run_scene(n: int, out: Path, *args, timeout: float = 180) -> subprocess.CompletedProcess:
    r = mpirun(n, ["-m", "warp_sphdem", "run", *args, "--out", out, "--quiet"], timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def frames(path: Path, phase: str = "soil") -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        for k in sorted(f["frames"]):
            g = f["frames"][k]
            out[int(g.attrs["step"])] = {n: g[phase][n][()] for n in g[phase]}
    return out


def assert_same_run(a: Path, b: Path, *, tol: float = TOL, phase: str = "soil"):
    fa, fb = frames(a / "frames.h5", phase), frames(b / "frames.h5", phase)
    assert sorted(fa) == sorted(fb)
    for step in fa:
        x, y = fa[step], fb[step]
        assert len(x["position"]) == len(y["position"]), step
        assert np.array_equal(x["id"], y["id"])
        assert int(x["active"].sum()) == int(y["active"].sum()), f"step {step}: active particles differ"
        assert np.array_equal(x["active"], y["active"]), f"step {step}: different particles retired"
        err = np.abs(x["position"] - y["position"]).max()
        assert err <= tol, f"step {step}: positions differ by {err:.3g} m > {tol:.3g} m"


def against_one_rank(tmp_path_factory, name: str, n: int, *scene) -> Path:
    """A folder holding the scene run on one rank (``n1``, run once for every ``n``) and on ``n`` ranks."""
    base = tmp_path_factory.getbasetemp() / name
    if not (base / "n1" / "summary.json").exists():
        run_scene(1, base / "n1", *scene)
    run_scene(n, base / f"n{n}", *scene)
    return base


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mpi")
    for n in (1, 2, 4):
        run_scene(n, base / f"n{n}", *SCENE, "--end-time", END)
    return base


@pytest.mark.parametrize("n", [2, 4])
def test_ranks_match_one_rank(runs, n):
    assert_same_run(runs / "n1", runs / f"n{n}")
    import json

    s1 = json.loads((runs / "n1" / "summary.json").read_text())
    sn = json.loads((runs / f"n{n}" / "summary.json").read_text())
    assert sn["status"] == "completed" and sn["particles"] == s1["particles"]
    m1, mn = s1["metrics"], sn["metrics"]
    assert mn["initial_mass_kg"] == m1["initial_mass_kg"]  # mass conserved exactly
    assert mn["discharged_mass_kg"] == m1["discharged_mass_kg"] > 0.0
    assert not (runs / f"n{n}" / "summary.json.tmp").exists()
    par = sn["solver_stats"]["parallel"]
    assert par["ranks"] == n and par["axis"] == "x" and par["migrations"] > 0
    assert "parallel" not in s1["solver_stats"]


def test_start_line_names_the_transport(tmp_path):
    r = run_scene(2, tmp_path / "run", *SCENE, "--end-time", "0.01")
    # each rank takes a GPU where there is one: device rows are staged through pinned host memory there
    where = "pinned host buffers" if cuda_available() else "host buffers"
    assert "2 MPI ranks" in r.stderr and f"transport: {where}" in r.stderr
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["checkpoint.h5", "frames.h5", "scene.toml",
                                                                    "summary.json"]


def test_end_of_run_reports_the_split(tmp_path):
    r = mpirun(2, ["-m", "warp_sphdem", "run", "bounce", "--resolution", "ci", "--end-time", "0.02",
                   "--out", tmp_path / "run"], timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("ranks: 2 slabs along z; held/owned ") == 1, r.stdout[-2000:]


@pytest.mark.parametrize("n", [2, 4])
def test_bounce_migrates_the_grain(tmp_path_factory, n):
    """One grain falling through the slab boundaries (split along z) and back: the same bounce."""
    import json

    base = against_one_rank(tmp_path_factory, "bounce", n, "bounce", "--resolution", "ci", "--end-time", "0.08")
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-6)
    par = json.loads((base / f"n{n}" / "summary.json").read_text())["solver_stats"]["parallel"]
    assert par["ranks"] == n and par["axis"] == "z" and par["migrations"] > 0


def test_wet_soil_carries_its_bridges(tmp_path):
    """Cohesion: liquid bridges, their volumes and counts migrate and are read across the slab boundary."""
    wet = ["ground-collapse-wet", "--resolution", "ci", "--set", "domain.outlet.open_time=0.01", "--end-time", "0.06"]
    run_scene(1, tmp_path / "n1", *wet)
    run_scene(2, tmp_path / "n2", *wet)
    assert_same_run(tmp_path / "n1", tmp_path / "n2")


@pytest.mark.parametrize("n", [2, 4])
def test_dam_break_solves_the_pressure_across_ranks(tmp_path_factory, n):
    import json

    base = against_one_rank(tmp_path_factory, "dam-break", n, "dam-break", "--resolution", "ci", "--end-time", "0.05")
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-5, phase="water")
    s1, sn = (json.loads((base / f"n{k}" / "summary.json").read_text()) for k in (1, n))
    w1, wn = s1["solver_stats"]["water"], sn["solver_stats"]["water"]
    assert wn["cg_unconverged_steps"] == 0 and abs(wn["cg_iterations_mean"] - w1["cg_iterations_mean"]) <= 1.0
    assert abs(sn["metrics"]["volume_drift_rel"] - s1["metrics"]["volume_drift_rel"]) <= 1e-5
    assert sn["solver_stats"]["parallel"]["ranks"] == n


def test_rank_local_multigrid_solves_the_same_pressure_in_fewer_iterations(tmp_path):
    """``water.ppe_preconditioner = "multigrid"`` across 2 ranks: CG with each rank's hybrid cycle over its
    own rows. The flow is the one-rank multigrid run's (positions within the dam-break tolerance; measured
    7.5e-9 m on 2 ranks, 2.2e-8 on 4) and the iterations lie between the one-rank cycle's and Jacobi's
    (measured, mean per step to 0.05 s: 17.6 one rank, 20.2 on 2 ranks, 23.2 on 4, Jacobi 28.6): the
    rank-local cycle does not see across the slab face."""
    import json

    scene = ["dam-break", "--resolution", "ci", "--end-time", "0.05"]
    mg = ["--set", "water.ppe_preconditioner=multigrid"]
    run_scene(1, tmp_path / "mg1", *scene, *mg)
    run_scene(2, tmp_path / "mg2", *scene, *mg)
    run_scene(1, tmp_path / "jacobi1", *scene, "--set", "water.ppe_preconditioner=jacobi")
    assert_same_run(tmp_path / "mg1", tmp_path / "mg2", tol=1e-5, phase="water")
    s1, s2, sj = (json.loads((tmp_path / k / "summary.json").read_text()) for k in ("mg1", "mg2", "jacobi1"))
    assert s2["solver_stats"]["parallel"]["ppe"] == "multigrid-cg across ranks"
    it1, it2, itj = (s["solver_stats"]["water"]["cg_iterations_mean"] for s in (s1, s2, sj))
    assert s2["solver_stats"]["water"]["cg_unconverged_steps"] == 0
    assert it1 <= it2 <= 0.8 * itj
    assert abs(s2["metrics"]["volume_drift_rel"] - s1["metrics"]["volume_drift_rel"]) <= 1e-5


@pytest.mark.parametrize("n", [2, 4])
def test_ground_collapse_couples_across_ranks(tmp_path_factory, n):
    """Soil and water coupled, split by the same slabs: the same grains and water retired at every frame
    (the discharged masses equal exactly) and the positions within the tolerances above (measured at ci to
    0.1 s: 1.0e-5 m soil, 7e-7 m water; allowed 1e-4 m, 1 % of a grain, and 1e-5 m)."""
    import json

    base = against_one_rank(tmp_path_factory, "ground-collapse", n, "ground-collapse", "--resolution", "ci")
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-4, phase="soil")
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-5, phase="water")
    m1, mn = (json.loads((base / f"n{k}" / "summary.json").read_text())["metrics"] for k in (1, n))
    for key in ("discharged_soil_final_kg", "discharged_water_final_kg", "initial_soil_kg", "initial_water_kg"):
        assert mn[key] == m1[key], key
    assert abs(mn["surface_settlement_final_m"] - m1["surface_settlement_final_m"]) <= 1e-4


BOX_SUPPLY = ["--set", "water.supply.region=box", "--set", "water.supply.level=0.07", "--set", "water.supply.rise=0.4",
              "--set", "water.supply.period=0.3", "--set", "water.supply.duration=0.15",
              "--set", "water.supply.close_outlet=true", "--set", "water.supply.reserve=2e-4"]


@pytest.mark.parametrize("n", [2, 4])
def test_groundwater_supply_places_the_same_particles_across_ranks(tmp_path_factory, n):
    """``water.supply`` (the box region, from its reserve) across ranks: every frame has the same water
    active and the same pass counts as one rank (the same particles on the same sites), the supplied and
    discharged masses are equal, some particles travelled to their site's rank first, and the positions lie
    within the coupled tolerances (measured to 0.12 s: 4.8e-5 m soil, 7.5e-7 m water on 2 and 4 ranks)."""
    import json

    base = against_one_rank(tmp_path_factory, "supply", n, "ground-collapse", "--resolution", "ci", "--end-time", "0.12",
                            *BOX_SUPPLY)
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-4, phase="soil")
    assert_same_run(base / "n1", base / f"n{n}", tol=1e-5, phase="water")
    f1, fn = frames(base / "n1" / "frames.h5", "water"), frames(base / f"n{n}" / "frames.h5", "water")
    assert all(np.array_equal(f1[k]["supply_count"], fn[k]["supply_count"]) for k in f1)
    last = max(f1)
    assert f1[last]["supply_count"].sum() > 20
    s1, sn = (json.loads((base / f"n{k}" / "summary.json").read_text()) for k in (1, n))
    for key in ("supplied_water_kg", "discharged_water_kg", "reserve_water_kg", "initial_water_kg"):
        assert sn["metrics"][key] == s1["metrics"][key], key
    par = sn["solver_stats"]["parallel"]
    assert par["supply_placed"] == int(f1[last]["supply_count"].sum()) and par["supply_moved"] > 0


def test_one_rank_imports_no_mpi():
    """``mpiexec -n 1`` is the single-device path: no mpi4py, no driver."""
    code = ("import sys; from warp_sphdem import load_scene, Simulation; "
            "s = Simulation(load_scene('bounce', resolution='ci').scene, 'cpu', log=lambda m: None); "
            "s.advance(3); assert s.parallel is None and 'mpi4py' not in sys.modules; print('ok')")
    r = mpirun(1, ["-c", code], timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]


def test_unsupported_scene_is_refused(tmp_path):
    r = mpirun(2, ["-m", "warp_sphdem", "run", "ground-collapse", "--resolution", "ci", "--set", "modules.coupling=false",
                   "--out", tmp_path / "r"], timeout=180)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "MPI ranks needs a scene of soil, water or both coupled; run this scene on one rank" in r.stderr
    assert not (tmp_path / "r").exists()


def test_free_fall_splits_without_ghosts(tmp_path):
    """Ballistic grains read no neighbour: on 2 ranks every frame is bitwise the one-rank run's, and the
    grains, thrown along +x, migrate."""
    for n in (1, 2):
        run_scene(n, tmp_path / f"n{n}", "free-fall", "--resolution", "ci")
    assert_same_run(tmp_path / "n1", tmp_path / "n2", tol=0.0)
    import json

    s1, s2 = (json.loads((tmp_path / f"n{n}" / "summary.json").read_text()) for n in (1, 2))
    assert s2["metrics"] == s1["metrics"]
    assert s2["solver_stats"]["parallel"]["migrations"] > 0


def test_checkpoint_of_two_ranks_resumes_on_one_and_four(runs, tmp_path):
    run_scene(2, tmp_path / "two", *SCENE, "--end-time", "0.06")
    for n in (1, 4):
        shutil.copytree(tmp_path / "two", tmp_path / f"on{n}")
        r = mpirun(n, ["-m", "warp_sphdem", "run", "--resume", tmp_path / f"on{n}", "--end-time", END, "--quiet"])
        assert r.returncode == 0, r.stderr[-3000:]
        assert "Warning" not in r.stderr, r.stderr[-3000:]  # every rank replays the same frames
        assert_same_run(runs / "n1", tmp_path / f"on{n}")


def test_overflow_stops_every_rank_with_last_good(tmp_path):
    """A list overflow found on any rank is reduced at the guard check: every rank stops with exit code 3,
    rank 0 saves last_good.h5 in the run folder and the message comes once."""
    r = mpirun(2, ["-m", "warp_sphdem", "run", *SCENE, "--end-time", "0.02", "--set", "soil.contact_capacity=4",
                   "--out", tmp_path / "run", "--quiet"])
    assert r.returncode == 3, r.stderr[-2000:]
    assert r.stderr.count("soil.contact_capacity: 4 neighbour-list entries overflowed") == 1
    assert (tmp_path / "run" / "last_good.h5").exists()


def _rank_pid(root_pid: int, rank: int):
    """The pid of MPI rank ``rank`` among the descendants of ``root_pid`` (Linux /proc), or None."""
    children = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    todo, seen = [root_pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        todo.extend(children.get(p, []))
    for p in seen[1:]:
        try:
            env = Path(f"/proc/{p}/environ").read_bytes().split(b"\0")
        except OSError:
            continue
        names = (f"PMI_RANK={rank}".encode(), f"OMPI_COMM_WORLD_RANK={rank}".encode())  # MPICH, Open MPI
        if any(n in env for n in names) and b"warp_sphdem" in Path(f"/proc/{p}/cmdline").read_bytes():
            return p
    return None


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="finds the rank's process through /proc")
def test_killed_rank_stops_every_rank(tmp_path):
    out = tmp_path / "run"
    cmd = [MPIEXEC, "-n", "2", sys.executable, "-m", "warp_sphdem", "run", *SCENE, "--end-time", "0.8",
           "--set", "time.checkpoint_interval=0.02", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env({"WARP_SPHDEM_MPI_TIMEOUT": "10"}),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        t0 = time.monotonic()
        while not (out / "checkpoint.h5").exists():
            assert proc.poll() is None, proc.stdout.read()[-2000:]
            assert time.monotonic() - t0 < 120, "no checkpoint within 120 s"
            time.sleep(0.2)
        pid = _rank_pid(proc.pid, 1)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        t_kill = time.monotonic()
        rc = proc.wait(timeout=30)
        assert rc != 0 and time.monotonic() - t_kill < 30
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    from warp_sphdem.io.checkpoint import load_checkpoint

    arrays, attrs = load_checkpoint(out / "checkpoint.h5")
    assert attrs["step"] > 0 and "soil/x" in arrays


FAIL_SCRIPT = """
import sys, time
from warp_sphdem.parallel.comm import communicator, exchange, guarded
comm = communicator()
mode = sys.argv[1]
with guarded():
    if comm.Get_rank() == 1:
        if mode == "raise":
            raise RuntimeError("disk full")
        time.sleep(120)  # hangs: never reaches the exchange
    with exchange("a test exchange"):
        comm.barrier()
"""


@pytest.mark.parametrize("mode", ["raise", "hang"])
def test_failing_rank_names_itself(mode):
    """An exception on one rank ends both with its rank and cause; a rank that stops answering ends both
    through the watchdog of the rank waiting for it."""
    t0 = time.monotonic()
    r = mpirun(2, ["-c", FAIL_SCRIPT, mode], timeout=60, extra_env={"WARP_SPHDEM_MPI_TIMEOUT": "3"})
    assert r.returncode != 0 and time.monotonic() - t0 < 30
    if mode == "raise":
        assert "rank 1 of 2 failed: RuntimeError: disk full" in r.stderr
    else:
        assert "rank 0 of 2 failed: no answer from another rank for 3 s during a test exchange" in r.stderr


SNAPSHOT_CASE = """
import sys
from warp_sphdem.io.checkpoint import Snapshot, save_checkpoint
from warp_sphdem.scene.loading import load_scene
from warp_sphdem.simulation import Simulation

out, mode = sys.argv[1], sys.argv[2]
sc = load_scene("ground-collapse-dry", resolution="ci", overrides=["domain.outlet.open_time=0.0"], gpu=False).scene
sim = Simulation(sc, "cpu", log=lambda m: None)
snap = Snapshot(sim)
for k in range(3):
    sim.advance(4)
    if mode == "snapshot" or k < 2:
        assert sim.check_guard(whole=False) is None
        snap.take()
if mode == "snapshot":
    assert snap.layout[0][-1]  # decomposed: the copy holds each rank's own slab
    sim.advance(4)  # the live state moves on past the copy
    snap.save(out)
else:
    assert sim.check_guard(whole=True) is None
    save_checkpoint(sim, out)
"""


def test_snapshot_between_frames_saves_the_gathered_state(tmp_path):
    """A guard check between frames leaves each of 2 ranks its own slab; the last good copy taken then,
    saved after further steps, is bitwise the whole state gathered at that step."""
    script = tmp_path / "case.py"
    script.write_text(SNAPSHOT_CASE)
    for mode in ("snapshot", "gathered"):
        r = mpirun(2, [script, tmp_path / f"{mode}.h5", mode])
        assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(tmp_path / "snapshot.h5", "r") as a, h5py.File(tmp_path / "gathered.h5", "r") as b:
        assert a.attrs["step"] == b.attrs["step"] == 12
        names = []
        a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        assert "soil/x" in names or any(n.startswith("soil/") for n in names)
        for n in names:
            assert np.array_equal(a[n][()], b[n][()]), n
        x = next(a[n][()] for n in names if n in ("soil/x", "soil/position"))
        assert np.abs(x).max() < 1.0  # every grain in the box: none left parked by a rank that did not own it
