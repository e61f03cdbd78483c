"""This process's place among the ranks, read from the launcher's environment (no MPI call)."""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["World", "world", "is_writer"]

_SIZE_VARS = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")
_RANK_VARS = ("PMI_RANK", "OMPI_COMM_WORLD_RANK")
_LOCAL_VARS = ("MPI_LOCALRANKID", "OMPI_COMM_WORLD_LOCAL_RANK")


@dataclass(frozen=True)
class World:
    size: int = 1
    rank: int = 0
    local_rank: int = 0


def _env_int(names, default: int) -> int:
    for n in names:
        v = os.environ.get(n)
        if v is not None and v.strip().lstrip("-").isdigit():
            return int(v)
    return default


def world() -> World:
    """This process's place among the ranks, from the launcher's environment (no MPI call)."""
    size = _env_int(_SIZE_VARS, 1)
    rank = _env_int(_RANK_VARS, 0)
    return World(size=max(1, size), rank=rank, local_rank=_env_int(_LOCAL_VARS, rank))


def is_writer() -> bool:
    """True on the rank that writes the run's files (rank 0, or the only process)."""
    return world().rank == 0

