"""Device code of warp-sphdem: Warp ``@wp.func`` / ``@wp.kernel`` modules only, one per stage of the step.

Installed as ``warp_sphdem.kernels`` (setuptools ``package-dir``). Host orchestration lives in
``warp_sphdem``.
"""

# Largest fixed-size loop Warp unrolls in the modules whose kernels sweep the neighbour cells of a uniform
# grid (GRID_LOOP_MODULES). Warp's default (16) unrolls the 27-cell sweep into 27 copies of the pair body:
# compiled for sm_90, correct_and_move then takes 255 registers and a 104-byte spill frame, density_and_surface
# 127, fluid_at_soil 188, wall_pressure_extrapolate 244 (one 256-thread block per SM); with 1 they take 96,
# 69, 141 and under 64; on the CPU the coupled ci scene builds in a third of the time from a cold kernel
# cache (25 -> 8.5 s) and steps 2-8 % faster, with the same result bitwise (the same operations in the
# same order).
# tools/kernel_resources.py, bench/NOTES.md; tools/bench.py --coupled-variants unroll16 times the other.
GRID_LOOP_MAX_UNROLL = 1
GRID_LOOP_MODULES = ("neighbors", "solvers.dem.neighbors", "solvers.isph.predictor", "solvers.isph.ppe",
                     "solvers.isph.corrector", "solvers.coupling")
