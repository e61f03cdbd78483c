"""The benchmark run on one device (:class:`Bench`: rows into the results file, a failing case recorded as
a row) and its throughput cases: the DEM on the two packings, the ISPH water block, the scaled coupled
ground collapse and the compilation of every kernel module."""

from __future__ import annotations

import os
import time
from pathlib import Path

from warp_sphdem.bench.results import ResultsFile, git_commit, now
from warp_sphdem.bench.resources import default_contact_module, kernel_modules
from warp_sphdem.bench.scenes import (COUPLED_EXTRA_SETTLE, coupled_scene, coupled_tile, lattice_scene,
                                      make_sim, poured_scene, tile_for, tile_packing, water_block_scene)
from warp_sphdem.bench.timing import copy_bandwidth, kernel_profile, sync, time_steps


def solver_stats(sim) -> dict:
    """``<solver>_stats`` rows: each solver's scalar statistics."""
    row = {}
    for k, s in sim.solvers.items():
        stats = s.stats()
        if stats:
            row[f"{k}_stats"] = {a: b for a, b in stats.items() if isinstance(b, (int, float, str, bool))}
    return row


class Bench:
    """One benchmark run on ``device``: the options every case shares and the results file."""

    def __init__(self, device, out: Path, command: str, seconds: float, cache: Path | None, fresh: bool,
                 settle_time: float, quiet: bool = False):
        import warp as wp

        self.device = device
        self.gpu = device.is_cuda
        self.seconds = seconds
        self.cache = cache
        self.settle_time = settle_time
        self.chunk = None
        self.numbering = "cell"  # scene.numbering of every case; rows of another carry it in their name
        self.quiet = quiet
        self.commit = git_commit()
        self.bw = copy_bandwidth(device)
        head = dict(device=str(device), device_name=device.name, warp_version=wp.__version__,
                    copy_bandwidth_bytes_per_s=self.bw, date=now(), command=command)
        self.results = ResultsFile(out, device, head, fresh)
        self.say(f"device {device} ({device.name}), Warp {wp.__version__}, copy bandwidth {self.bw / 1e9:.1f} GB/s, "
                 f"commit {self.commit}")

    @property
    def path(self) -> Path:
        return self.results.path

    @property
    def rows(self) -> list:
        return self.results.rows

    def say(self, msg: str):
        if not self.quiet:
            print(msg, flush=True)

    def add(self, row: dict):
        if self.numbering != "cell":
            row["name"] = f"{row['name']}-{self.numbering}"
        row.setdefault("numbering", self.numbering)
        row.setdefault("commit", self.commit)
        row.setdefault("date", now())
        row.setdefault("device", str(self.device))
        self.results.add(row)
        pss = row.get("particle_steps_per_s")
        extra = f", {row['wall_s_per_sim_s']:.3g} wall s per sim s" if row.get("wall_s_per_sim_s") else ""
        self.say(f"  {row['name']}: {row.get('particles', 0)} particles, "
                 + (f"{pss:.3e} particle-steps/s" if pss else "-") + extra
                 + (f"  ERROR {row['error']}" if row.get("error") else ""))

    def save(self):
        self.results.save()

    def guarded(self, name: str, fn, *args, **kw):
        """Runs a case; a failure becomes a row with its error (the next cases still run)."""
        import gc

        try:
            return fn(*args, **kw)
        except Exception as e:  # noqa: BLE001 - a benchmark row records any failure
            msg = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"[:400]
            self.add(dict(name=name, particles=kw.get("n") or (args[0] if args and isinstance(args[0], int) else 0),
                          particle_steps_per_s=None, bytes_per_particle=None, error=msg))
            return None
        finally:
            gc.collect()

    # -- generic timing of a built simulation
    def measure(self, name: str, build, *, extra=None, profile: bool = False, chunk: int | None = None) -> dict:
        free_before = self.device.free_memory if self.gpu else None
        t0 = time.perf_counter()
        sim = build()
        setup = time.perf_counter() - t0
        free0 = self.device.free_memory if self.gpu else None
        n = sum(sim.particle_counts().values())
        self.say(f"  {name}: {n} particles set up in {setup:.1f} s")
        st = time_steps(sim, self.seconds, chunk or self.chunk, log=self.say)
        row = dict(name=name, particles=int(n), particle_counts=sim.particle_counts(),
                   particle_steps_per_s=n * st["steps"] / st["wall_s"],
                   bytes_per_particle=sim.device_bytes() / max(n, 1), setup_s=setup, **st)
        if free0 is not None:
            # what the card's free memory fell by while the scene was built (Warp's allocator included)
            row["device_free_bytes"] = int(free0)
            row["device_allocated_bytes"] = int(free_before - free0)
        row.update(solver_stats(sim))
        if sim.substeps > 1:
            row["dem_substeps"] = sim.substeps
        if extra:
            row.update(extra(sim))
        if profile and self.gpu:
            row["kernel_profile"] = kernel_profile(sim, 2)
        del sim
        return row

    def poured_tile(self, n: int) -> dict:
        """The settled tile of the ``poured`` packing for about ``n`` grains (read from the cache)."""
        return tile_for(n, str(self.device), self.cache, self.say, self.settle_time)

    # -- DEM
    def dem(self, sizes, packings=("poured", "lattice")):
        for packing in packings:
            for n in sizes:
                for cohesion in (False, True):
                    name = f"dem-{packing}-{'cohesion' if cohesion else 'dry'}-{n}"
                    self.guarded(name, self._dem_one, n, packing, cohesion, name)

    def _dem_one(self, n, packing, cohesion, name):
        def extra(sim):
            dem = sim.solvers["soil"]
            cnt = dem.contact_counts()
            lens = dem.list_lengths()
            # contacts: the pairs holding contact history (with cohesion also bridged pairs apart) plus the
            # walls touched, per grain; list entries: the Verlet-list candidates per grain
            return dict(contacts_per_grain=float(cnt.mean()), list_entries_per_grain=float(lens.mean()),
                        list_entries_max=int(lens.max()), contact_capacity=int(sim.scene.soil.contact_capacity),
                        neighbor_skin_d=float(sim.scene.soil.neighbor_skin))

        if packing == "poured":
            tile = self.poured_tile(n)
            pts, kx, ky = tile_packing(tile, n)
            W = float(tile["width_m"])
            info = dict(packing="poured", packing_detail=(
                f"random loose fill poured and settled in a walled {W * 1e3:.0f} mm tile "
                f"({len(tile['points'])} grains, bed {tile['bed_height_m'] * 1e3:.1f} mm), {kx} x {ky} tiles"),
                tile_solid_fraction=tile["solid_fraction"], tile_settle_max_speed=tile["settle_max_speed"],
                tile_settle_time_s=self.settle_time)

            def build():
                return make_sim(poured_scene(pts, (kx * W, ky * W), tile["bed_height_m"], cohesion, name), self.device,
                                self.numbering)
        else:
            info = dict(packing="lattice", packing_detail="jittered cubic lattice at 0.98 d in a closed box")

            def build():
                return make_sim(lattice_scene(n, cohesion), self.device, self.numbering)
        row = self.measure(name, build, extra=extra, profile=(n >= 1_000_000))
        row.update(info, cohesion=cohesion)
        self.add(row)

    # -- ISPH
    def isph(self, sizes):
        for n in sizes:
            name = f"isph-block-{n}"
            self.guarded(name, self._isph_one, n, name)

    def _isph_one(self, n, name):
        def extra(sim):
            w = sim.solvers["water"]
            return dict(cg_tolerance=float(sim.scene.water.ppe_tolerance), wall_particles=int(getattr(w, "n_wall", 0)))

        row = self.measure(name, lambda: make_sim(water_block_scene(n), self.device, self.numbering), extra=extra,
                           profile=(n >= 1_000_000))
        row["scene"] = "water block 1 x 1 x 2 in a walled tank twice its length, d = 3 mm"
        self.add(row)

    # -- coupled
    def coupled(self, sizes):
        for n in sizes:
            name = f"coupled-ground-collapse-scaled-{n}"
            self.guarded(name, self._coupled_one, n, name)

    def _coupled_one(self, n, name):
        tile = coupled_tile(n, str(self.device), self.cache, self.say, self.settle_time)
        sc, desc = coupled_scene(n, tile, self.gpu)
        row = self.measure(name, lambda: make_sim(sc, self.device, self.numbering), profile=(n >= 1_000_000))
        row.update(scene=desc, packing="poured", tile_solid_fraction=tile["solid_fraction"],
                   tile_settle_max_speed=tile["settle_max_speed"],
                   tile_settle_time_s=self.settle_time + COUPLED_EXTRA_SETTLE)
        self.add(row)

    # -- compilation
    def compile(self):
        self.guarded("compile", self._compile)

    def _compile(self):
        """Every kernel module compiled for the device at once (Warp's parallel module build where it has
        one), timed: the one-off cost that later cases then load from the kernel cache. The factory-made
        kernels (the contact kernel) are those that the solvers of a small coupled scene build."""
        import warp as wp

        from warp_sphdem.scene.loading import load_scene

        kernel_modules()
        default_contact_module()  # the factory's default kernel joins the parallel build
        workers = os.cpu_count() or 1
        t0 = time.perf_counter()
        try:
            wp.force_load(device=self.device, max_workers=workers)
        except TypeError:  # a Warp without parallel module builds
            workers = 1
            wp.force_load(device=self.device)
        wall = time.perf_counter() - t0
        # then what building and stepping small scenes still compiles (kernels made for a scene's options)
        t0 = time.perf_counter()
        for scene in ("ground-collapse", "dam-break"):
            sim = make_sim(load_scene(scene, resolution="ci", gpu=self.gpu).scene, self.device)
            sim.advance(2)
            sync(self.device)
        rest = time.perf_counter() - t0
        self.add(dict(name="compile", particles=0, particle_steps_per_s=None, bytes_per_particle=None,
                      compile_wall_s=wall, workers=workers, small_scenes_s=rest, compile_total_s=wall + rest,
                      note="every imported kernel module built for this device in parallel, then two ci scenes "
                           "built and stepped (their scene-specific kernels); near 0 where the kernel cache held "
                           "them"))
