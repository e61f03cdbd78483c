"""The validation suite behind ``warp-sphdem validate``: each case of ``validation/<case>/case.py`` runs a
scene (or a small set-up of its own), measures one or more quantities and compares them with a published
or analytic reference within a stated tolerance.

A case module defines ``NAME``, ``TITLE``, ``RESOLUTIONS`` (the names it accepts, cheapest first),
``DEFAULT_CPU`` and ``DEFAULT_GPU`` (the resolution used when none is asked for) and
``run(resolution, device) -> list[Check]``. The case folders ship inside the installed package as
``warp_sphdem.validation_cases`` (package data); in a source checkout they are read from ``validation/``.

Results go to ``validation/results-<device>.json`` under the current folder (``--out`` names another
file); the device is ``cpu`` or the CUDA card's name with every character other than a letter, digit,
``-`` or ``.`` replaced by ``_``. Exit code 0: every case that ran passed; 1: at least one failed;
2: bad input (nothing run, nothing written).
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from warp_sphdem.scene.config import SceneError

__all__ = ["Check", "CaseResult", "case_dir", "case_names", "load_case", "run_scene", "run_case",
           "validate", "device_label"]

MODES = ("abs", "rel", "max", "min", "true")


@dataclass
class Check:
    """One compared quantity.

    ``mode``: ``abs`` |measured - reference| <= tolerance; ``rel`` |measured / reference - 1| <= tolerance;
    ``max`` measured <= tolerance (an error against a table or a model, reference its name); ``min``
    measured >= tolerance; ``true`` measured is a boolean that must hold (an observed behaviour)."""

    quantity: str
    measured: object
    reference: object
    tolerance: object
    mode: str
    unit: str = ""
    kind: str = "analytic"  # "analytic", "published data" or "published observation"
    note: str = ""
    passed: bool = field(default=False)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"Check.mode: '{self.mode}'; allowed: {', '.join(MODES)}")
        for k in ("measured", "reference", "tolerance"):  # numpy scalars to plain numbers (JSON)
            v = getattr(self, k)
            if hasattr(v, "item") and not isinstance(v, (str, bytes)):
                setattr(self, k, v.item())
        self.passed = bool(self._passes())

    def _passes(self) -> bool:
        m = self.measured
        if self.mode == "true":
            return bool(m) is True
        if m is None or not isinstance(m, (int, float)) or not math.isfinite(m):
            return False
        if self.mode == "abs":
            return abs(m - self.reference) <= self.tolerance
        if self.mode == "rel":
            return abs(m / self.reference - 1.0) <= self.tolerance
        if self.mode == "max":
            return m <= self.tolerance
        return m >= self.tolerance

    def tolerance_text(self) -> str:
        if self.mode == "abs":
            return f"+- {_fmt(self.tolerance)}{_u(self.unit)}"
        if self.mode == "rel":
            return f"+- {100 * self.tolerance:g} %"
        if self.mode == "max":
            return f"<= {_fmt(self.tolerance)}{_u(self.unit)}"
        if self.mode == "min":
            return f">= {_fmt(self.tolerance)}{_u(self.unit)}"
        return "holds"

    def as_dict(self) -> dict:
        d = asdict(self)
        d["tolerance_text"] = self.tolerance_text()
        return d


@dataclass
class CaseResult:
    case: str
    title: str
    resolution: str
    seconds: float
    checks: list
    passed: bool
    error: str = ""

    def as_dict(self) -> dict:
        return {"case": self.case, "title": self.title, "resolution": self.resolution,
                "seconds": round(self.seconds, 2), "passed": self.passed, "error": self.error,
                "checks": [c.as_dict() for c in self.checks]}


def _u(unit: str) -> str:
    return f" {unit}" if unit else ""


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, (int, float)):
        return f"{v:.4g}"
    return str(v)


# -- the case folders ----------------------------------------------------------------------------------------
def case_dir() -> Path:
    """The folder holding the case folders: the installed package data, else ``validation/`` of a checkout."""
    installed = Path(__file__).resolve().parent / "validation_cases"
    if installed.is_dir():
        return installed
    try:
        from importlib import resources

        p = Path(str(resources.files("warp_sphdem.validation_cases")))
        if p.is_dir():
            return p
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parents[1] / "validation"


def case_names() -> list[str]:
    return sorted(p.parent.name for p in case_dir().glob("*/case.py"))


def load_case(name: str):
    path = case_dir() / name / "case.py"
    if not path.is_file():
        raise SceneError(f"validate: '{name}' is not a validation case; allowed: {', '.join(case_names())}")
    spec = importlib.util.spec_from_file_location(f"warp_sphdem_validation_{name.replace('-', '_')}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# -- helpers the cases use -----------------------------------------------------------------------------------
_RUNS: dict = {}  # one process runs a scene once: dry-discharge and wet-discharge share the dry box


def run_scene(scene: str, resolution: str, device: str, overrides=(), end_time=None) -> dict:
    """Run a scene in a temporary folder and return its summary (``metrics`` included); a run that does
    not complete raises RuntimeError with its status. Runs are kept for the process: the same arguments
    return the same summary."""
    key = (scene, resolution, device, tuple(overrides), end_time)
    if key not in _RUNS:
        _RUNS[key] = _run_scene(scene, resolution, device, overrides, end_time)
    return _RUNS[key]


def _run_scene(scene, resolution, device, overrides, end_time) -> dict:
    from warp_sphdem.runner import RunOptions, run

    with tempfile.TemporaryDirectory(prefix="warp-sphdem-validate-") as tmp:
        res = run(RunOptions(scene=scene, device=device, out=str(Path(tmp) / "run"), resolution=resolution,
                             overrides=tuple(overrides), end_time=end_time, quiet=True))
    if res.exit_code != 0:
        raise RuntimeError(f"{scene} ({resolution}) ended with status {res.summary.get('status')}: "
                           f"{res.summary.get('message', '')}")
    return res.summary


def device_label(device: str) -> str:
    """``cpu`` or the CUDA card's name, made safe for a file name."""
    if device == "cpu":
        return "cpu"
    import warp as wp

    name = wp.get_device(device).name
    return re.sub(r"[^A-Za-z0-9.\-]", "_", name)


def _resolution_for(mod, requested: str | None, gpu: bool) -> str | None:
    if requested is None:
        return mod.DEFAULT_GPU if gpu else mod.DEFAULT_CPU
    return requested if requested in mod.RESOLUTIONS else None


def run_case(mod, resolution: str, device: str) -> CaseResult:
    t0 = time.perf_counter()
    try:
        checks = list(mod.run(resolution, device))
        err = ""
    except Exception as e:  # a case that cannot finish fails, and the others still run
        checks, err = [], f"{type(e).__name__}: {e}"
    secs = time.perf_counter() - t0
    ok = bool(checks) and all(c.passed for c in checks) and not err
    return CaseResult(mod.NAME, mod.TITLE, resolution, secs, checks, ok, err)


def _commit() -> str | None:
    """The source checkout's commit (None for an installed package)."""
    root = Path(__file__).resolve().parents[1]
    if not (root / "pyproject.toml").is_file() or not (root / "validation").is_dir():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def _print_case(r: CaseResult):
    status = "PASS" if r.passed else "FAIL"
    print(f"{r.case} ({r.resolution}, {r.seconds:.1f} s): {status}", flush=True)
    if r.error:
        print(f"  error: {r.error}")
    for c in r.checks:
        print(f"  {'pass' if c.passed else 'FAIL'}  {c.quantity}: measured {_fmt(c.measured)}{_u(c.unit)}, "
              f"reference {_fmt(c.reference)}{_u(c.unit) if isinstance(c.reference, (int, float)) else ''}, "
              f"tolerance {c.tolerance_text()}", flush=True)


def validate(cases=None, device: str | None = None, resolution: str | None = None, out: str | None = None) -> int:
    """Run the named cases (default: all) and write the results file; returns the exit code."""
    from warp_sphdem.runner import resolve_device

    names = case_names()
    chosen = list(cases) if cases else names
    for n in chosen:
        if n not in names:
            raise SceneError(f"validate: '{n}' is not a validation case; allowed: {', '.join(names)}")
    dev = resolve_device(device)
    gpu = dev.startswith("cuda")
    mods = [load_case(n) for n in chosen]
    plan, skipped = [], []
    for m in mods:
        res = _resolution_for(m, resolution, gpu)
        if res is None:
            if cases:  # named explicitly: bad input
                raise SceneError(f"--resolution: case '{m.NAME}' has no '{resolution}'; allowed: "
                                 f"{', '.join(m.RESOLUTIONS)}")
            skipped.append(m.NAME)
            continue
        plan.append((m, res))
    if not plan:
        raise SceneError(f"--resolution: no case has '{resolution}'")
    label = device_label(dev)
    path = Path(out) if out else Path("validation") / f"results-{label}.json"
    import warp as wp

    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)  # no start-up banner or module-load lines
    results = []
    for m, res in plan:
        r = run_case(m, res, dev)
        _print_case(r)
        results.append(r)
    for n in skipped:
        print(f"{n}: skipped (no '{resolution}' resolution)")
    npass = sum(r.passed for r in results)
    print(f"{npass} of {len(results)} cases passed" + (f", {len(skipped)} skipped" if skipped else ""))
    doc = {"device": label, "warp": wp.config.version, "commit": _commit(),
           "date": time.strftime("%Y-%m-%d", time.gmtime()), "python": sys.version.split()[0],
           "resolution": resolution or "default", "passed": npass == len(results),
           "skipped": skipped, "cases": [r.as_dict() for r in results]}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")
    return 0 if npass == len(results) else 1
