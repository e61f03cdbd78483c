"""``warp-sphdem run`` on several ranks: each rank's device and output, and the failure handling.

Rank 0 runs the command as given and writes the run folder; the others run the same command quietly, with
their own device, and write nothing (``warp_sphdem.parallel.is_writer``; a fresh run gives them a scratch
folder for the files the runner creates itself, removed at the end) and print nothing but their failure. Any exception on a rank ends every
rank (:func:`warp_sphdem.parallel.comm.guarded`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile

from warp_sphdem.parallel.ranks import world

__all__ = ["on_ranks"]


def on_ranks(args, run, options):
    """The run's result on this rank, or None with one rank (the caller then runs as always).

    ``run`` and ``options`` are the runner's ``run`` and ``RunOptions``, passed in because the runner sits
    above this package."""
    w = world()
    if w.size <= 1:
        return None
    from warp_sphdem.parallel.comm import communicator, guarded, rank_device

    communicator()
    scratch = tempfile.mkdtemp(prefix=f"warp-sphdem-rank{w.rank}-") if w.rank > 0 else None
    out = args.out if w.rank == 0 else f"{scratch}/run"
    # the USD stage is rank 0's too: the others leave it out even where the scene asks for it
    overrides = tuple(args.overrides) + (("output.usd=false",) if w.rank > 0 else ())
    opts = options(scene=args.scene, device=args.device or rank_device(), out=out, end_time=args.end_time,
                   resolution=args.resolution, overrides=overrides, quiet=args.quiet or w.rank > 0,
                   usd=args.usd and w.rank == 0, resume=args.resume)
    # the other ranks' reports repeat rank 0's (the same gathered state) and name their scratch folder
    quiet = open(os.devnull, "w") if w.rank > 0 else None
    try:
        with guarded(), contextlib.redirect_stdout(quiet or sys.stdout), contextlib.redirect_stderr(quiet or sys.stderr):
            return run(opts)
    finally:
        if scratch is not None:
            quiet.close()
            shutil.rmtree(scratch, ignore_errors=True)
