"""Device code of :mod:`warp_sphdem.solvers.isph`: the SPH kernel and pair terms (``kernel``), the
predictor (``predictor``), the pressure Poisson equation (``ppe``) and the corrector (``corrector``)."""
