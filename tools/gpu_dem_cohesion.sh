#!/bin/bash
# The shortest device call for issue 9's last figure: DEM at 4e6 with every feature on, dry and with
# cohesion (and the early-gather variant), in one process on one card; JSON to $OUT/dem_4e6_cohesion.json,
# rewritten after each case. REPEAT=1 times dry and cohesive once more at the end (run-to-run spread).
#   run 2 of the gpu-warp pair: source .gpuwarp/gw.sh >/dev/null 2>&1; bash tools/gpu_dem_cohesion.sh
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:$PWD/tools:$PYTHONPATH
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | head -1
timeout ${LIMIT:-200} python3 -c "
import json, warp as wp
wp.config.quiet = True
from bench_dem import bench_dem
cases = [(False, None), (True, None), (True, {'early_gather': True})]
if '${REPEAT:-}':
    cases += [(False, None), (True, None)]
r = []
for coh, opts in cases:
    r += bench_dem('cuda:0', [4000000], 20, cohesion=coh, kernel_options=opts)
    print(r[-1]['name'], '%.3e' % r[-1]['particle_steps_per_s'], flush=True)
    json.dump({'warp_version': wp.__version__, 'device': wp.get_device('cuda:0').name, 'results': r}, open('$OUT/dem_4e6_cohesion.json', 'w'), indent=1)
"
