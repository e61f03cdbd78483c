"""USD stages of a run for usdview / Omniverse: written frame by frame during ``run --usd``, or afterwards
from ``frames.h5`` by ``warp-sphdem export-usd``.

Stage layout (SI: ``metersPerUnit = 1``, ``upAxis = Z``)::

    /World                   Xform, the default prim
    /World/soil, /World/water
                             UsdGeom.Points of the phase's active particles (``ids`` tell them apart):
                             time-sampled ``points`` (m), ``velocities`` (m/s), ``widths`` (2 radius, m),
                             ``ids``, ``extent``; primvars ``vz`` (m/s, up positive), ``speed`` and what the
                             run holds (``pressure``, ``porosity``, ``saturation``, ...); ``displayColor``
                             from the ``color_by`` field on its fixed range (:mod:`warp_sphdem.io.colors`)
    /World/walls/<face>      Mesh per solid face; a floor with an outlet is 4 quads around the opening
    /World/outlet            Mesh: the opening itself, a translucent red quad
    /World/cylinders/cN      Cylinder walls, their lift time-sampled

Time code = simulated time / ``time.output_interval`` = output frame number; ``framesPerSecond = 24``.

Memory: a ``.usdc`` layer is saved after every frame; the crate format appends the new samples to the file
and keeps the saved ones file-backed, so memory stays bounded by one frame. ``.usda`` (``--ascii``) is
text, rewritten whole on save, so it is saved once at the end: use it for small runs. A stage reopened at
``--resume`` drops the samples later than the resumed time (a killed run may have saved frames past its
last checkpoint); one that cannot be read is kept as ``scene.usdc.damaged`` and rebuilt from ``frames.h5``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from warp_sphdem.io.colors import COLOR_FIELDS, color_range, colormap, derive_field
from warp_sphdem.io.run_folder import open_run
from warp_sphdem.scene.config import SceneError
from warp_sphdem.scene.schema import Scene

__all__ = ["UsdWriter", "export_usd", "colormap", "derive_field", "color_range", "COLOR_FIELDS",
           "TIME_FIELDS"]

# fields that never become primvars (they are the Points schema attributes)
_SCHEMA_FIELDS = ("position", "velocity", "radius", "id", "active")
TIME_FIELDS = ("vz", "speed", "pressure", "porosity", "saturation", "density", "free_surface", "omega")


def _source(source) -> tuple:
    """(scene, largest particle id, simulated time) of a Scene (an export: ids from the frames, no time) or
    of a Simulation (a live run)."""
    if isinstance(source, Scene):
        return source, 0, None
    return source.scene, max([p.count - 1 for p in source.phases.values()] + [0]), source.time


class UsdWriter:
    """A run's USD stage, one frame per :meth:`write`. ``source``: the
    :class:`~warp_sphdem.simulation.Simulation` of a live run, or the Scene of an export. ``append`` reopens
    an existing stage after ``--resume``, cut at the simulation's time."""

    def __init__(self, path, source, *, append: bool = False, color_by: str = "vz", fields=None,
                 save_every_frame: bool | None = None):
        from pxr import Sdf, Usd

        self.path = Path(path)
        self.scene, self.max_id, self.resume_time = _source(source)
        self.color_by = color_by
        self.fields = None if fields is None else list(fields)
        self.tcps = 1.0 / self.scene.time.output_interval
        ascii_ = self.path.suffix == ".usda"
        self.save_every_frame = (not ascii_) if save_every_frame is None else save_every_frame
        self.frames = 0
        self.start = None
        self.end = None
        layer = None
        if append:  # a stage missing or unreadable at --resume is rebuilt from frames.h5
            layer = self._reopen() if self.path.exists() else self._rebuild()
        if layer is None:
            if self.path.exists():
                self.path.unlink()
            layer = Sdf.Layer.CreateNew(str(self.path))
            self.stage = Usd.Stage.Open(layer)
            self._setup_stage()
        self.layer = layer
        self._save()

    # ---- stage ----------------------------------------------------------------------------------------
    def _setup_stage(self):
        from pxr import UsdGeom

        st = self.stage
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.z)
        st.SetTimeCodesPerSecond(self.tcps)
        st.SetFramesPerSecond(24.0)
        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        lo, hi, cmap, label = color_range(self.scene, self.color_by, max_id=self.max_id)
        st.GetRootLayer().customLayerData = {
            "warp_sphdem:scene": self.scene.scene.name,
            "warp_sphdem:units": "SI (m, s, kg)",
            "warp_sphdem:time_code": f"time code = simulated time / {self.scene.time.output_interval:g} s",
            "warp_sphdem:displayColor": f"{self.color_by} ({label}) in [{lo:g}, {hi:g}] via {cmap}",
        }
        self._add_walls()

    def _add_walls(self):
        from pxr import Gf, UsdGeom, Vt

        st = self.stage
        d = self.scene.domain
        lo, hi = np.asarray(d.lo, float), np.asarray(d.hi, float)
        UsdGeom.Scope.Define(st, "/World/walls")

        def quad_mesh(path, quads, color, opacity):
            m = UsdGeom.Mesh.Define(st, path)
            pts = [p for q in quads for p in q]
            m.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts]))
            m.CreateFaceVertexCountsAttr(Vt.IntArray([4] * len(quads)))
            m.CreateFaceVertexIndicesAttr(Vt.IntArray(list(range(4 * len(quads)))))
            m.CreateDoubleSidedAttr(True)
            m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            a = np.asarray(pts, float)
            m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*a.min(0)), Gf.Vec3f(*a.max(0))]))
            m.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))
            m.CreateDisplayOpacityAttr(Vt.FloatArray([opacity]))
            return m

        def face(axis, value):
            u, v = [a for a in range(3) if a != axis]
            q = []
            for cu, cv in ((lo[u], lo[v]), (hi[u], lo[v]), (hi[u], hi[v]), (lo[u], hi[v])):
                p = [0.0, 0.0, 0.0]
                p[axis], p[u], p[v] = value, cu, cv
                q.append(p)
            return q

        def rect(x0, x1, y0, y1, z):
            return [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]

        gray = (0.6, 0.6, 0.62)
        names = {"x-": "x_lo", "x+": "x_hi", "y-": "y_lo", "y+": "y_hi", "z-": "floor", "z+": "ceiling"}
        o = d.outlet
        for wall in d.walls:
            axis = "xyz".index(wall[0])
            value = lo[axis] if wall[1] == "-" else hi[axis]
            if wall == "z-" and o.shape == "rect":
                ox0, ox1 = o.center[0] - 0.5 * o.size[0], o.center[0] + 0.5 * o.size[0]
                oy0, oy1 = o.center[1] - 0.5 * o.size[1], o.center[1] + 0.5 * o.size[1]
                z = lo[2]
                # floor with a hole: front and back strips full width, left and right strips beside the hole
                quads = [rect(lo[0], hi[0], lo[1], oy0, z), rect(lo[0], hi[0], oy1, hi[1], z),
                         rect(lo[0], ox0, oy0, oy1, z), rect(ox1, hi[0], oy0, oy1, z)]
                quads = [q for q in quads if q[1][0] > q[0][0] + 1e-12 and q[2][1] > q[1][1] + 1e-12]
                quad_mesh(f"/World/walls/{names[wall]}", quads, gray, 0.35)
            else:
                quad_mesh(f"/World/walls/{names[wall]}", [face(axis, value)], gray, 0.15)
        if o.shape == "rect":
            ox0, ox1 = o.center[0] - 0.5 * o.size[0], o.center[0] + 0.5 * o.size[0]
            oy0, oy1 = o.center[1] - 0.5 * o.size[1], o.center[1] + 0.5 * o.size[1]
            quad_mesh("/World/outlet", [rect(ox0, ox1, oy0, oy1, lo[2])], (0.9, 0.1, 0.1), 0.25)
        for i, c in enumerate(d.cylinders):
            cyl = UsdGeom.Cylinder.Define(st, f"/World/cylinders/c{i}")
            cyl.CreateAxisAttr(UsdGeom.Tokens.z)
            cyl.CreateRadiusAttr(float(c.radius))
            cyl.CreateHeightAttr(float(c.height))
            cyl.CreateDisplayOpacityAttr(Vt.FloatArray([0.2]))
            cyl.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*gray)]))
            cyl.AddTranslateOp().Set(Gf.Vec3d(c.center[0], c.center[1], c.base + 0.5 * c.height))

    def _reopen(self, *, rebuilt: bool = False):
        """The existing stage with samples after the resumed time removed; one that cannot be read is
        rebuilt (:meth:`_rebuild`)."""
        from pxr import Sdf, Usd

        cut = self._code(float("inf") if self.resume_time is None else self.resume_time)
        try:
            layer = Sdf.Layer.FindOrOpen(str(self.path))
            if layer is None:
                raise RuntimeError("unreadable")
            self.stage = Usd.Stage.Open(layer)
            codes = set()
            for prim in self.stage.Traverse():
                for attr in prim.GetAttributes():
                    for t in attr.GetTimeSamples():
                        if t > cut + 1e-6:
                            attr.ClearAtTime(t)
                        else:
                            codes.add(t)
        except Exception:
            self.stage = None  # release the layer so the rebuild can create the file anew
            if rebuilt:
                return None
            return self._rebuild()
        if codes:
            self.start, self.end = min(codes), max(codes)
            self.frames = len(codes)
        return layer

    def _rebuild(self):
        """The stage anew from ``frames.h5`` up to the resumed time; an unreadable one kept as ``.damaged``."""
        frames_h5 = self.path.parent / "frames.h5"
        if self.path.exists():
            os.replace(self.path, self.path.with_name(self.path.name + ".damaged"))
        if not frames_h5.exists():
            return None
        w = _export(frames_h5, self.scene, self.path, stride=1, fields=self.fields, color_by=self.color_by,
                    t_max=self.resume_time)
        w.close()
        return self._reopen(rebuilt=True)

    def _code(self, t: float) -> float:
        return round(float(t) * self.tcps, 6)

    def _save(self):
        if self.save_every_frame:
            self.layer.Save()

    # ---- frames ---------------------------------------------------------------------------------------
    def write(self, time: float, fields: dict):
        """Add one frame: ``fields[phase][name]`` host arrays as given to ``frames.h5`` (``active`` always)."""
        from pxr import Gf, Sdf, UsdGeom, Vt

        code = self._code(time)
        st = self.stage
        lo, hi, cmap, _ = color_range(self.scene, self.color_by, max_id=self.max_id)
        for phase, arrays in fields.items():
            if "position" not in arrays:
                continue
            keep = np.asarray(arrays.get("active", np.ones(len(arrays["position"]))), bool)
            path = f"/World/{phase}"
            prim = st.GetPrimAtPath(path)
            pts = UsdGeom.Points(prim) if prim and prim.IsValid() else UsdGeom.Points.Define(st, path)
            x = np.ascontiguousarray(arrays["position"][keep], np.float32)
            pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(x), code)
            if "velocity" in arrays:
                pts.GetVelocitiesAttr().Set(
                    Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(arrays["velocity"][keep], np.float32)), code)
            r = arrays["radius"][keep].astype(np.float32) if "radius" in arrays else np.zeros(len(x), np.float32)
            pts.GetWidthsAttr().Set(Vt.FloatArray.FromNumpy(2.0 * r), code)
            if "id" in arrays:
                pts.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(arrays["id"][keep].astype(np.int64)), code)
            rmax = float(r.max()) if len(r) else 0.0
            if len(x):
                ext = [Gf.Vec3f(*(x.min(0) - rmax).tolist()), Gf.Vec3f(*(x.max(0) + rmax).tolist())]
            else:
                ext = [Gf.Vec3f(0, 0, 0), Gf.Vec3f(0, 0, 0)]
            pts.GetExtentAttr().Set(Vt.Vec3fArray(ext), code)
            pv = UsdGeom.PrimvarsAPI(pts)
            names = [n for n in TIME_FIELDS if derive_field(arrays, n) is not None]
            names += [n for n in arrays if n not in names and n not in _SCHEMA_FIELDS]
            if self.fields is not None:
                names = [n for n in names if n in self.fields]
            for n in names:
                a = np.asarray(derive_field(arrays, n))[keep]
                if a.ndim == 2 and a.shape[1] == 3:
                    var = pv.GetPrimvar(n) if pv.HasPrimvar(n) else pv.CreatePrimvar(
                        n, Sdf.ValueTypeNames.Float3Array, UsdGeom.Tokens.vertex)
                    var.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, np.float32)), code)
                elif a.ndim == 1:
                    var = pv.GetPrimvar(n) if pv.HasPrimvar(n) else pv.CreatePrimvar(
                        n, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
                    var.Set(Vt.FloatArray.FromNumpy(a.astype(np.float32)), code)
            c = derive_field(arrays, self.color_by)
            color = pts.GetDisplayColorPrimvar()
            if not color.HasAuthoredInterpolation():  # the schema defines the attribute; author it once
                color = pts.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
                color.GetAttr().SetCustomData({"field": self.color_by, "colormap": cmap, "range": Gf.Vec2d(lo, hi)})
            if c is None:  # this phase lacks the field: one neutral colour per point
                rgb = np.full((len(x), 3), 0.7, np.float32)
            else:
                rgb = colormap(np.asarray(c)[keep], lo, hi, cmap)
            color.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(rgb)), code)
        self._lift_cylinders(time, code)
        self.start = code if self.start is None else min(self.start, code)
        self.end = code if self.end is None else max(self.end, code)
        st.SetStartTimeCode(self.start)
        st.SetEndTimeCode(self.end)
        self.frames += 1
        self._save()

    def _lift_cylinders(self, time, code):
        from pxr import Gf, UsdGeom

        for i, c in enumerate(self.scene.domain.cylinders):
            if c.lift_speed <= 0.0:
                continue
            prim = self.stage.GetPrimAtPath(f"/World/cylinders/c{i}")
            op = UsdGeom.Xformable(prim).GetOrderedXformOps()[0]
            z = c.base + 0.5 * c.height + c.lift_speed * max(0.0, time - c.lift_start)
            op.Set(Gf.Vec3d(c.center[0], c.center[1], z), code)

    def close(self):
        if self.layer is not None:
            self.layer.Save()
            self.layer = None
            self.stage = None


def _export(frames_h5: Path, scene, out_path: Path, *, stride: int, fields, color_by: str, t_max=None):
    import h5py

    with h5py.File(frames_h5, "r") as f:
        keys = sorted(f["frames"])
        max_id = 0
        if keys:
            g0 = f["frames"][keys[0]]
            max_id = max([int(g0[ph]["id"][()].max()) for ph in g0 if "id" in g0[ph] and len(g0[ph]["id"])] + [0])
        w = UsdWriter(out_path, scene, color_by=color_by, fields=fields, save_every_frame=False)
        w.max_id = max_id
        for i, key in enumerate(keys[::stride]):
            g = f["frames"][key]
            t = float(g.attrs["time"])
            if t_max is not None and t > t_max + 1e-12:
                break
            w.write(t, {ph: {n: g[ph][n][()] for n in g[ph]} for ph in g})
            # export: one save per few frames bounds memory as in the live writer without a save per frame
            if out_path.suffix == ".usdc" and i % 8 == 7:
                w.layer.Save()
    return w


def export_usd(run_dir, stride: int = 1, fields=None, ascii: bool = False, color_by: str = "vz") -> int:
    """``warp-sphdem export-usd``: RUN_DIR/scene.usdc (or .usda) from RUN_DIR/frames.h5. Exit code."""
    run = open_run(run_dir, "export-usd")
    if int(stride) < 1:
        raise SceneError(f"export-usd --stride: {stride} is out of range; allowed: an integer >= 1")
    if color_by not in COLOR_FIELDS:
        raise SceneError(f"export-usd --color-by: '{color_by}' is not a colour field; "
                         f"allowed: {', '.join(COLOR_FIELDS)}")
    if isinstance(fields, str):
        fields = [s.strip() for s in fields.split(",") if s.strip()]
    if fields is not None:
        bad = [n for n in fields if n not in TIME_FIELDS]
        if bad:
            raise SceneError(f"export-usd --fields: '{bad[0]}' is not a primvar field; "
                             f"allowed: {', '.join(TIME_FIELDS)}")
    out = run.path / ("scene.usda" if ascii else "scene.usdc")
    tmp = out.with_name("export-tmp" + out.suffix)
    w = _export(run.frames, run.scene, tmp, stride=int(stride), fields=fields, color_by=color_by)
    n = w.frames
    w.close()
    os.replace(tmp, out)
    from pxr import Sdf

    cached = Sdf.Layer.Find(str(out))  # a stage of this process still holding the old file
    if cached is not None:
        cached.Reload(force=True)
    print(f"wrote {out} ({n} frames)")
    return 0
