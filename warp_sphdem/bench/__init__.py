"""``warp-sphdem bench``: throughput of the production step on one device, written to
``bench/results/<card>.json``.

Every case builds a scene, lets ``Simulation.advance`` compile and (on CUDA) capture the step, then times
whole chunks of steps until a wall-time target is reached; set-up, compilation and output are reported
apart from the steady-state time. Groups (``--only``):

- ``dem``: the DEM alone, every feature on (tangential history, rotation, rolling friction, walls), dry
  and with liquid-bridge cohesion, on two packings: ``poured`` (a random loose fill poured onto the floor
  of a walled tile and settled by the DEM itself, then tiled side by side; see
  :func:`warp_sphdem.bench.scenes.poured_tile`) and ``lattice`` (a jittered cubic lattice at 0.98 d, every
  grain pressed against its six lattice neighbours). Rows report contacts and neighbour-list entries per grain.
- ``isph``: a water block in a walled tank (PPE at the validation tolerance 1e-6).
- ``coupled``: the ground-collapse geometry scaled up: a poured bed over a floor opening of 30 % of the
  width, pore water to the top of the bed and a clear water layer above, about half soil, half water.
- ``main``: the ground-collapse scene as ``warp-sphdem run`` runs it (outputs on): once in this process
  with the time in the steps and in the outputs apart and a per-kernel profile, once end to end as a
  separate ``warp-sphdem run`` process.
- ``compile``: every kernel module built for the device at once (the one-off cost that the kernel cache
  then saves).
- ``memory``: the largest one-phase scene that fits the device (or the bytes per particle, free memory
  and count that show why a target count does not).
- ``ncu``: Nsight Compute over a short run of each of DEM, ISPH and coupled (CUDA with ``ncu`` only):
  measured DRAM bytes and time per kernel, the roofline fraction against the measured copy bandwidth.

Rows hold ``name``, ``particles``, ``particle_steps_per_s``, ``bytes_per_particle`` (device bytes of the
simulation per particle), ``commit``, ``date`` and what each case measures. The file keeps the rows of
earlier runs on the same card whose names this run does not measure (each row carries its own date and
commit); ``--fresh`` starts it anew.

Modules: ``cli`` (the options, the run of the groups, ``python -m warp_sphdem.bench``), ``results`` (the
results file), ``scenes`` (the packings and scenes), ``timing`` (steady-state timing of the step, the
per-kernel profile), ``cases`` (the run on one device; the dem, isph, coupled and compile groups),
``mainjob``, ``memory``, ``ncu`` (their groups and the profiling target) and ``resources`` (registers and
occupancy of every kernel from its cubin).
"""

from warp_sphdem.bench.cli import DEFAULT_GROUPS, GROUPS, add_arguments, main, run_bench

__all__ = ["main", "run_bench", "add_arguments", "GROUPS", "DEFAULT_GROUPS"]
