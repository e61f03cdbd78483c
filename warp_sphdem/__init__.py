"""warp-sphdem: incompressible SPH water coupled with DEM soil, in NVIDIA Warp.

The Python API, the names a script needs::

    load_scene(name_or_path, resolution=, overrides=)  -> LoadedScene (.scene: the validated Scene)
    Simulation(scene, device)                         model, state and solvers on one device
        .advance(k) / .run_until(t)                   step it
        .numpy(phase)                                 a phase's particles as host arrays, by field name
        .model, .state, .control                      Model (constants), State (what changes), Control
    run(RunOptions(scene, out=, end_time=, ...))      a whole run with its outputs, as ``warp-sphdem run``

The names resolve on first use, so importing the package stays light (Warp loads with the simulation;
kernels compile on first launch).
"""

from __future__ import annotations

import os as _os
from importlib import import_module as _import_module
from typing import TYPE_CHECKING as _TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the module that defines it
_API = {
    "load_scene": "warp_sphdem.scene.loading",
    "LoadedScene": "warp_sphdem.scene.loading",
    "Scene": "warp_sphdem.scene.schema",
    "SceneError": "warp_sphdem.scene.config",
    "Model": "warp_sphdem.model",
    "State": "warp_sphdem.state",
    "Control": "warp_sphdem.state",
    "FIELDS": "warp_sphdem.state",
    "Simulation": "warp_sphdem.simulation",
    "Diverged": "warp_sphdem.guard",
    "run": "warp_sphdem.runner",
    "RunOptions": "warp_sphdem.runner",
    "RunResult": "warp_sphdem.runner",
}
__all__ = ["__version__", *_API]

if _TYPE_CHECKING:  # the same names for type checkers and readers
    from warp_sphdem.guard import Diverged
    from warp_sphdem.model import Model
    from warp_sphdem.runner import RunOptions, RunResult, run
    from warp_sphdem.scene.config import SceneError
    from warp_sphdem.scene.loading import LoadedScene, load_scene
    from warp_sphdem.scene.schema import Scene
    from warp_sphdem.simulation import Simulation
    from warp_sphdem.state import FIELDS, Control, State


def __getattr__(name: str):
    if name in _API:
        value = getattr(_import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'warp_sphdem' has no attribute '{name}'")


def __dir__():
    return sorted(set(globals()) | set(_API))


# In a source checkout (``python -m pytest`` from the repository root puts it first on sys.path) the
# device code sits beside this package in ``kernels/`` instead of inside it, where setuptools'
# package-dir mapping installs it as ``warp_sphdem.kernels``: make the same name resolve there too.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")) and _os.path.isfile(
        _os.path.join(_root, "kernels", "__init__.py")) and _os.path.isfile(_os.path.join(_root, "pyproject.toml")):
    __path__.append(_root)  # noqa: F821 - the package's own search path
