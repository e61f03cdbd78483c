"""Device code of :mod:`warp_sphdem.solvers`, one module (or package) per host module of the same name."""
