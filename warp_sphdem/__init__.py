"""warp-sphdem: incompressible SPH water coupled with DEM soil, in NVIDIA Warp.

Importing the package is light: Warp kernels are compiled on first launch.
"""

import os as _os

__version__ = "0.1.0"
__all__ = ["__version__"]

# In a source checkout (``python -m pytest`` from the repository root puts it first on sys.path) the
# device code sits beside this package in ``kernels/`` instead of inside it, where setuptools'
# package-dir mapping installs it as ``warp_sphdem.kernels``: make the same name resolve there too.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")) and _os.path.isfile(
        _os.path.join(_root, "kernels", "__init__.py")) and _os.path.isfile(_os.path.join(_root, "pyproject.toml")):
    __path__.append(_root)  # noqa: F821 - the package's own search path
