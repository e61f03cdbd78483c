"""The solvers of one step: DEM soil (``dem``, with liquid bridges from ``cohesion``), ISPH water
(``isph``, its pressure solve in ``pcg`` and ``multigrid``), their two-way coupling (``coupling``, drag
laws in ``closures``), the groundwater supply (``supply``) and the ballistic integrator (``ballistic``)."""
