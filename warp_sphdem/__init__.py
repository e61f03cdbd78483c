"""warp-sphdem: incompressible SPH water coupled with DEM soil, in NVIDIA Warp.

Importing the package is light: Warp kernels are compiled on first launch.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
