"""Which multi-rank driver a scene gets, or why it has none."""

from __future__ import annotations

from warp_sphdem.scene.config import SceneError

__all__ = ["driver_for"]


def driver_for(sim):
    """The soil's :class:`~.dem_domain.DemDomain` for a scene of DEM soil alone, the water's
    :class:`~.water_domain.WaterDomain` for water alone, :class:`~.coupled_domain.CoupledDomain` for both
    coupled, :class:`~.ballistic_domain.BallisticDomain` for soil without contacts; else a SceneError that
    names what runs across ranks."""
    from warp_sphdem.solvers.ballistic import BallisticSolver
    from warp_sphdem.solvers.dem import DemSolver

    soil = sim.solvers.get("soil")
    if sim.water is None and isinstance(soil, DemSolver):
        from warp_sphdem.parallel.dem_domain import DemDomain

        return DemDomain(sim)
    if isinstance(soil, DemSolver) and sim.water is not None and "coupling" in sim.solvers:
        from warp_sphdem.parallel.coupled_domain import CoupledDomain

        return CoupledDomain(sim)
    if soil is None and sim.water is not None and "coupling" not in sim.solvers:
        from warp_sphdem.parallel.water_domain import WaterDomain

        return WaterDomain(sim)
    if sim.water is None and isinstance(soil, BallisticSolver):
        from warp_sphdem.parallel.ballistic_domain import BallisticDomain

        return BallisticDomain(sim)
    from warp_sphdem.parallel.comm import communicator

    raise SceneError(f"{sim.scene.scene.name}: running on {communicator().Get_size()} MPI ranks needs a scene of "
                     f"soil, water or both coupled; run this scene on one rank")
