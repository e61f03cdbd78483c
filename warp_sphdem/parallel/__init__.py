"""One scene across several MPI ranks (``mpiexec -n N warp-sphdem run SCENE``).

The rank count comes from the launcher's environment (MPICH/Hydra ``PMI_SIZE``, Open MPI
``OMPI_COMM_WORLD_SIZE``), so a plain run, or a run of one rank, neither imports mpi4py nor changes a
single launch: :func:`attach` returns None and the simulation steps exactly as on one device. With more than
one rank, :mod:`warp_sphdem.parallel.comm` starts MPI (the ``mpi`` extra: mpi4py and MPICH from PyPI),
gives each rank its device and the failure handling, and :mod:`warp_sphdem.parallel.slabs` splits a phase
into slabs (the soil: :mod:`.dem_domain`; the water: :mod:`.water_domain`).
"""

from __future__ import annotations

from warp_sphdem.parallel.ranks import World, is_writer, world

__all__ = ["World", "world", "attach", "is_writer", "barrier"]


def barrier():
    """Wait for every rank (nothing on one rank)."""
    if world().size > 1:
        from warp_sphdem.parallel.comm import communicator, exchange

        comm = communicator()
        with exchange("a barrier"):
            comm.barrier()


def attach(sim):
    """The multi-rank driver of ``sim``, or None on one rank (the single-device step, unchanged)."""
    if world().size <= 1:
        return None
    from warp_sphdem.parallel.drivers import driver_for

    return driver_for(sim)
