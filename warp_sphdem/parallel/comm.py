"""MPI start-up, each rank's device, how arrays travel, and what happens when a rank fails.

mpi4py is imported here only, and only with more than one rank. Each rank takes ``cuda:<local rank>``
(modulo the GPUs of its host) where GPUs exist, else ``cpu``. Rows cross ranks as host buffers sent by
mpi4py, the one transport that every MPI has: on a GPU only the rows that travel are gathered on the device
and staged through pinned host memory (:mod:`.rows`); the start-up line names the transport.

Failure: an exception on any rank prints ``warp-sphdem: rank R of N failed: <cause>`` and calls
``MPI_Abort``, which ends every rank with a non-zero status (the launcher reports it). A watchdog thread
aborts the same way when one exchange waits longer than ``WARP_SPHDEM_MPI_TIMEOUT`` seconds (default 60):
a rank that died without an exception (killed, out of memory) leaves the others blocked in that exchange.
Checkpoints are written by rank 0 alone, atomically (``warp_sphdem.io.checkpoint``), so an abort leaves
the last one whole.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time as _time

from warp_sphdem.parallel.ranks import world

__all__ = ["communicator", "rank_device", "transport", "guarded", "exchange", "TIMEOUT_ENV"]

TIMEOUT_ENV = "WARP_SPHDEM_MPI_TIMEOUT"
_COMM = None
_WATCH = {"since": None, "what": ""}


def communicator():
    """COMM_WORLD (mpi4py), started on first use."""
    global _COMM
    if _COMM is None:
        from mpi4py import MPI

        _COMM = MPI.COMM_WORLD
        _start_watchdog()
    return _COMM


def rank_device() -> str:
    """``cuda:<local rank mod GPUs>`` where the host has GPUs, else ``cpu``."""
    import warp as wp

    n = wp.get_cuda_device_count()
    return f"cuda:{world().local_rank % n}" if n > 0 else "cpu"


def transport(device: str) -> str:
    """How this run moves arrays between ranks, for the start-up line."""
    from mpi4py import MPI

    lib = MPI.Get_library_version().strip().splitlines()[0]
    where = ("host buffers" if device == "cpu"
             else "pinned host buffers (the rows that travel gathered and scattered on the device)")
    return f"{world().size} MPI ranks ({lib}); transport: {where}"


def _abort(message: str, code: int = 1):
    w = world()
    err = sys.__stderr__  # the other ranks' reports are silenced (launch.on_ranks), their failure is not
    err.write(f"warp-sphdem: rank {w.rank} of {w.size} failed: {message}\n")
    err.flush()
    _time.sleep(0.5)  # the launcher forwards the message before the abort tears the ranks down
    communicator().Abort(code)
    os._exit(code)  # Abort does not return; this is for an MPI that lets it


@contextlib.contextmanager
def guarded():
    """Run the body; any exception on this rank ends every rank (MPI_Abort) with a message naming it (exit
    code 2 for bad input, as on one rank, else 1)."""
    try:
        yield
    except SystemExit:
        raise
    except BaseException as e:  # noqa: BLE001 - every failure must reach the other ranks
        from warp_sphdem.scene.config import SceneError

        _abort(f"{type(e).__name__}: {e}", 2 if isinstance(e, SceneError) else 1)


@contextlib.contextmanager
def exchange(what: str):
    """Mark a blocking exchange for the watchdog."""
    _WATCH["what"], _WATCH["since"] = what, _time.monotonic()
    try:
        yield
    finally:
        _WATCH["since"] = None


def _start_watchdog():
    limit = float(os.environ.get(TIMEOUT_ENV, "60"))

    def watch():
        while True:
            _time.sleep(0.5)
            since = _WATCH["since"]
            if since is not None and _time.monotonic() - since > limit:
                _abort(f"no answer from another rank for {limit:g} s during {_WATCH['what']} "
                       f"(a rank died or hangs; {TIMEOUT_ENV} sets the limit)")

    threading.Thread(target=watch, name="warp-sphdem-mpi-watchdog", daemon=True).start()
