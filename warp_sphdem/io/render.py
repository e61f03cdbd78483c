"""Quick-look pictures: ``warp-sphdem render RUN_DIR [--field vz] [--slice y=0.025] [--frames ...]``.

One PNG per chosen frame, ``RUN_DIR/render/<field>_<axis><value>_<frame>.png``: the particles of a slab
``|axis - value| < d`` (d: one particle diameter, the median over the frame) drawn at their true size in
the plane of the other two axes, coloured by the field on the fixed scale of
:func:`warp_sphdem.io.colors.color_range` (the same as the USD ``displayColor``), with a colour bar, a scale bar
in mm, the time stamp and the solid walls (the floor broken at the outlet) of the slice. Default slice:
the mid-plane of the thinner horizontal axis of the domain (for the paper's thin box, the x-z section).
Phases without the field are drawn in grey. matplotlib is an optional extra (``warp-sphdem[viz]``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from warp_sphdem.io.colors import COLOR_FIELDS, color_range, colormap, derive_field
from warp_sphdem.io.run_folder import open_run
from warp_sphdem.scene.config import SceneError

__all__ = ["render_run", "render_frame", "parse_slice", "parse_frames"]

_GREY = (0.75, 0.75, 0.75)


def _fail(msg):
    raise SceneError(msg)


def parse_slice(spec: str | None, scene):
    """(axis index, value in m) from ``y=0.025``; default the mid-plane of the thinner horizontal axis."""
    d = scene.domain
    if spec is None:
        axis = 0 if d.extent[0] <= d.extent[1] else 1
        return axis, 0.5 * (d.lo[axis] + d.hi[axis])
    try:
        name, value = spec.split("=", 1)
        axis = "xyz".index(name.strip().lower())
        value = float(value)
    except ValueError:
        _fail(f"render --slice: '{spec}' is not AXIS=VALUE; allowed: x=, y= or z= a position in m")
    if not math.isfinite(value):
        _fail(f"render --slice: '{spec}' is not a finite position in m")
    return axis, value


def parse_frames(spec: str | None, n: int) -> list[int]:
    """Frame indices from ``0,5,10``, ``0:20:5`` (Python slice), ``all`` or, by default, 6 evenly spaced."""
    if n == 0:
        return []
    if spec is None:
        return sorted(set(int(round(i)) for i in np.linspace(0, n - 1, min(6, n))))
    spec = spec.strip()
    try:
        if spec == "all":
            idx = list(range(n))
        elif ":" in spec:
            parts = [int(p) if p.strip() else None for p in spec.split(":")]
            idx = list(range(n))[slice(*parts)]
        else:
            idx = [int(p) for p in spec.split(",") if p.strip()]
    except ValueError:
        _fail(f"render --frames: '{spec}' is not a frame list; allowed: e.g. 0,5,10 or 0:20:5 or all")
    bad = [i for i in idx if not -n <= i < n]
    if bad:
        _fail(f"render --frames: frame {bad[0]} is out of range; allowed: 0 .. {n - 1}")
    return sorted(set(i % n for i in idx))


def _nice_length(span: float) -> float:
    """A 1-2-5 length near a fifth of ``span`` (m)."""
    target = span / 5.0
    if target <= 0:
        return 0.0
    e = 10.0 ** math.floor(math.log10(target))
    for m in (5.0, 2.0, 1.0):
        if m * e <= target:
            return m * e
    return e


def _view(scene, axis, frames_xyz):
    """The plot window (u, v axes and their ranges): the domain box when it has walls, else the particles'
    extent over the rendered frames."""
    u, v = [a for a in range(3) if a != axis]
    d = scene.domain
    if d.walls:
        lo, hi = np.asarray(d.lo, float), np.asarray(d.hi, float)
    else:
        pts = [x for x in frames_xyz if len(x)]
        if pts:
            allp = np.concatenate(pts)
            lo, hi = allp.min(0), allp.max(0)
        else:
            lo, hi = np.asarray(d.lo, float), np.asarray(d.hi, float)
    pad = 0.05 * max(hi[u] - lo[u], hi[v] - lo[v], 1e-6)
    return u, v, (lo[u] - pad, hi[u] + pad), (lo[v] - pad, hi[v] + pad)


def _floor_segments(scene, axis, value, u, v):
    """Wall segments of the slice plane at ``value`` along ``axis``."""
    d = scene.domain
    segs = []
    for w in d.walls:
        a = "xyz".index(w[0])
        if a == axis:
            continue
        val = d.lo[a] if w[1] == "-" else d.hi[a]
        other = v if a == u else u
        pieces = [(d.lo[other], d.hi[other])]
        o = d.outlet
        if w == "z-" and o.shape == "rect" and other in (0, 1):
            inside = True
            if axis in (0, 1):
                inside = abs(value - o.center[axis]) <= 0.5 * o.size[axis]
            if inside:
                c, half = o.center[other], 0.5 * o.size[other]
                pieces = [(d.lo[other], c - half), (c + half, d.hi[other])]
        for p0, p1 in pieces:
            if p1 > p0:
                segs.append(((val, val), (p0, p1)) if a == u else ((p0, p1), (val, val)))
    return segs


def render_frame(path: Path, scene, time: float, data: dict, *, field: str, axis: int, value: float,
                 view, max_id: int, dpi: int = 120):
    """Write one PNG of frame ``data`` ({phase: {name: array}}) to ``path``; returns particles drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.figure import Figure
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    u, v, ulim, vlim = view
    lo, hi, cmap_name, label = color_range(scene, field, max_id=max_id)
    radii = [a["radius"][np.asarray(a["active"], bool)] for a in data.values() if "radius" in a]
    radii = np.concatenate(radii) if radii else np.zeros(0)
    half = float(np.median(radii)) * 2.0 if len(radii) else 0.0

    aspect = (vlim[1] - vlim[0]) / max(ulim[1] - ulim[0], 1e-12)
    w_in = 6.4
    h_in = float(np.clip(w_in * aspect, 2.5, 9.0)) + 0.6
    fig = Figure(figsize=(w_in + 1.2, h_in), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    drawn = 0
    for phase in sorted(data):  # soil before water: water drawn on top, translucent
        a = data[phase]
        if "position" not in a:
            continue
        x = a["position"]
        keep = np.asarray(a["active"], bool) & (np.abs(x[:, axis] - value) < half)
        if not keep.any():
            continue
        f = derive_field(a, field)
        if f is None:
            rgb = np.tile(_GREY, (int(keep.sum()), 1))
        else:
            rgb = colormap(np.asarray(f)[keep], lo, hi, cmap_name)
        d = 2.0 * a["radius"][keep]
        alpha = 0.55 if phase == "water" else 1.0
        coll = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=np.c_[x[keep, u], x[keep, v]],
                                 offset_transform=ax.transData, facecolors=np.c_[rgb, np.full(len(d), alpha)],
                                 edgecolors="none")
        ax.add_collection(coll)
        drawn += int(keep.sum())
    for su, sv in _floor_segments(scene, axis, value, u, v):
        ax.plot(su, sv, color="0.25", lw=2.0, solid_capstyle="butt")
    ax.set_xlim(*ulim)
    ax.set_ylim(*vlim)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[u]} [m]")
    ax.set_ylabel(f"{'xyz'[v]} [m]")
    ax.set_title(f"t = {time:.4f} s", loc="left", fontsize=11, fontweight="bold")
    ax.set_title(f"{scene.scene.name}, |{'xyz'[axis]} - {value:.4g} m| < {half * 1e3:.3g} mm", loc="right",
                 fontsize=8)
    bar = _nice_length(ulim[1] - ulim[0])
    if bar > 0:
        ax.add_artist(AnchoredSizeBar(ax.transData, bar, f"{bar * 1e3:g} mm", "upper right", pad=0.4,
                                      color="black", frameon=True, size_vertical=0.01 * (vlim[1] - vlim[0])))
    from matplotlib.cm import ScalarMappable

    sm = ScalarMappable(norm=Normalize(lo, hi), cmap=ListedColormap(colormap(np.linspace(lo, hi, 256), lo, hi,
                                                                             cmap_name)))
    cb = fig.colorbar(sm, ax=ax, fraction=0.05, pad=0.02)
    cb.set_label(label)
    fig.savefig(path, dpi=dpi)
    return drawn


def render_run(run_dir, field: str = "vz", slice_spec: str | None = None, frames: str | None = None) -> int:
    """``warp-sphdem render``: PNGs under RUN_DIR/render/. Exit code (2 without matplotlib)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("warp-sphdem render needs matplotlib: pip install warp-sphdem[viz]", file=sys.stderr)
        return 2
    import h5py

    folder = open_run(run_dir, "render")
    run, scene = folder.path, folder.scene
    if field not in COLOR_FIELDS:
        _fail(f"render --field: '{field}' is not a colour field; allowed: {', '.join(COLOR_FIELDS)}")
    axis, value = parse_slice(slice_spec, scene)
    out = run / "render"
    out.mkdir(exist_ok=True)
    written = []
    with h5py.File(run / "frames.h5", "r") as f:
        keys = sorted(f["frames"])
        chosen = parse_frames(frames, len(keys))

        def load(i):
            g = f["frames"][keys[i]]
            return float(g.attrs["time"]), {ph: {n: g[ph][n][()] for n in g[ph]} for ph in g}

        if chosen:
            t0, first = load(chosen[0])
            present = set()
            for a in first.values():
                present |= {n for n in COLOR_FIELDS if derive_field(a, n) is not None}
            if field not in present:
                _fail(f"render --field: '{field}' is not in {run / 'frames.h5'}; present: "
                      f"{', '.join(sorted(present)) or 'none'} (add it to output.fields)")
            max_id = max([int(a["id"].max()) for a in first.values() if "id" in a and len(a["id"])] + [0])
            # the window from the positions only, read frame by frame
            xyz = []
            for i in chosen:
                g = f["frames"][keys[i]]
                for ph in g:
                    if "position" in g[ph]:
                        act = np.asarray(g[ph]["active"][()], bool)
                        xyz.append(g[ph]["position"][()][act])
            view = _view(scene, axis, xyz)
            del xyz
        for i in chosen:
            t, data = load(i)
            tag = f"{'xyz'[axis]}{value:+.4g}".replace("+", "p").replace("-", "m")
            path = out / f"{field}_{tag}_{i:06d}.png"
            render_frame(path, scene, t, data, field=field, axis=axis, value=value, view=view, max_id=max_id)
            written.append(path)
    print(f"wrote {len(written)} PNG(s) to {out}")
    return 0
