"""What every solver offers the simulation (:class:`Solver`); a solver subclasses it and overrides what
applies to it. Solvers are built as ``Solver(model, state, control, ...)`` and keep only the arrays they
were given, never the simulation."""

from __future__ import annotations

import math

__all__ = ["Solver", "LIST_FILL_WARN", "warn_count", "list_peak"]

# fraction of a neighbour list's capacity at which the run warns: a list this full is one denser packing
# or one faster compression away from the overflow that stops a run
LIST_FILL_WARN = 0.9


def warn_count(capacity: int) -> int:
    """The list length from which a build records its peak for the near-capacity warning."""
    return max(1, math.ceil(LIST_FILL_WARN * capacity - 1e-9))


def list_peak(now: int, overflow, capacity: int) -> tuple[int, int]:
    """``list_fill()`` of a solver whose builds record their peak in ``overflow[1]`` (from :func:`warn_count`
    up): (that peak, else the longest list ``now``; the capacity). Synchronises."""
    return max(int(now), min(int(overflow.numpy()[1]), int(capacity))), int(capacity)


class Solver:
    def dt_limit(self) -> float:
        """The largest stable time step, s (a request above it is refused or reduced)."""
        return float("inf")

    def dt_suggested(self) -> float:
        """The step the solver picks when the scene gives none, s."""
        return self.dt_limit()

    def limit_reason(self) -> str:
        """What bounds :meth:`dt_limit`, in words."""
        return "no stability limit"

    def step(self, dt: float) -> None:
        """Advance by ``dt`` s with device work only (no host synchronisation, no allocation), so that a
        sequence of steps can be captured in a CUDA graph."""

    def substeps(self, dt: float, n: int) -> None:
        """``n`` steps of ``dt / n`` s."""
        for _ in range(n):
            self.step(dt / n)

    def check(self, step: int) -> None:
        """Raise on a condition found on the device since the last check (e.g. a neighbour-list overflow,
        naming the scene key); ``step`` is the current step number, for the message. Synchronises."""

    def list_fill(self) -> tuple[int, int] | None:
        """(longest neighbour list of any build so far that reached :func:`warn_count`, else the longest
        now; its capacity), or None for a solver without a list. Synchronises."""
        return None

    def stats(self) -> dict:
        """Host-side statistics for ``summary.json`` (may synchronise; called per frame)."""
        return {}

    def reset_stats(self) -> None:
        """Start the accumulated statistics (e.g. CG iterations) afresh."""

    def state_arrays(self) -> dict:
        """Device arrays beyond the particles' that a checkpoint must hold to continue the run."""
        return {}

    def after_load(self, step: int) -> None:
        """Re-derive what depends on the state after a checkpoint was restored at step ``step``."""

    def device_bytes(self) -> int:
        """Device memory the solver holds beyond the particles' arrays, bytes."""
        return 0
