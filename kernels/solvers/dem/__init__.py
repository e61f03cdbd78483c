"""Device code of :mod:`warp_sphdem.solvers.dem`: the Verlet neighbour list with the pair history
(``neighbors``), the contact laws (``laws``), the wall contacts (``walls``), the contact-force kernel
(``contact``) and the integrator (``integrate``)."""
