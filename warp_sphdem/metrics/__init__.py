"""Scene metrics written to ``summary.json``: the registry (``registry``) and the metrics of the DEM
(``dem``), SPH (``sph``) and coupled (``coupled``) scenes."""

from warp_sphdem.metrics.registry import make_metrics, register

__all__ = ["make_metrics", "register"]
