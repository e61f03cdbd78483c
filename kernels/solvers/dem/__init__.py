"""Device code of :mod:`warp_sphdem.solvers.dem`: the neighbour list (``neighbors``), contact and wall
forces (``contact``) and the integrator (``integrate``)."""
