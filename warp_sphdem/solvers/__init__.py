"""The solvers of one step: DEM soil (``dem``, with liquid bridges from ``cohesion``), ISPH water
(``isph``, its wall particles in ``isph_walls``, its pressure solve in ``isph_ppe`` with ``pcg`` and
``multigrid``), their two-way coupling (``coupling``, drag laws in ``closures``), the groundwater supply
(``supply``) and the ballistic integrator (``ballistic``)."""
