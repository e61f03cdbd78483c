#!/bin/bash
# Session 14's device call (run 2 of the gpu-warp pair): DEM at 4e6 without and with cohesion (issue 9),
# then the coupled ground-collapse seed (90 mm opening) for 3 s at kappa 5, 8 (where
# this code's column test puts the paper's 4.2 calibration) and 15 (Table 1), each with its summary and a thinned mid-depth
# slab of frames (tools/thin_frames.py) under $OUT. At most 8 files come back: keep the count.
#   run 1: carry [".gpuwarp/gw.sh", ".gpuwarp/part-aa"]  command: source .gpuwarp/gw.sh
#   run 2: carry [".gpuwarp/gw.sh", ".gpuwarp/part-ab"]  command: source .gpuwarp/gw.sh >/dev/null 2>&1; bash tools/gpu_s14.sh
export PYTHONUNBUFFERED=1
export PYTHONPATH=$PWD:$PWD/tools:$PYTHONPATH
T0=$(date +%s); BUDGET=${BUDGET:-570}
left(){ echo $((BUDGET - ($(date +%s)-T0))); }
step(){ echo "== $(( $(date +%s)-T0 )) s: $*"; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | head -1
step dem at 4e6 without and with cohesion
timeout 170 python3 -c "import json, warp as wp; wp.config.quiet = True; from bench_dem import bench_dem; r = bench_dem('cuda:0', [4000000], 20) + bench_dem('cuda:0', [4000000], 20, cohesion=True) + bench_dem('cuda:0', [4000000], 20, cohesion=True, kernel_options={'early_gather': True}) + bench_dem('cuda:0', [4000000], 20) + bench_dem('cuda:0', [4000000], 20, cohesion=True); json.dump({'warp_version': wp.__version__, 'device': wp.get_device('cuda:0').name, 'results': r}, open('$OUT/dem_4e6_cohesion.json', 'w'), indent=1); [print(x['name'], '%.3e' % x['particle_steps_per_s']) for x in r]"
[ -n "$ONLY_DEM" ] && exit 0
for K in ${KAPPAS:-5 8 15}; do
  L=$(left); [ $L -lt 60 ] && { step "no time for kappa $K"; break; }
  step "ground-collapse seed, kappa $K, 3 s (limit $((L-10)) s)"
  /usr/bin/time -f "wall %e s" timeout $((L-10)) python3 -m warp_sphdem run ground-collapse --resolution seed \
    --end-time ${END:-3} --quiet --set soil.kappa=$K --out /tmp/gc_k$K 2>&1 | tail -3
  python3 tools/thin_frames.py /tmp/gc_k$K $OUT/gc_k$K --every 8 --half 0.0025 2>&1 | tail -1
  rm -f $OUT/gc_k$K/scene.toml
  python3 -c "import json; m = json.load(open('/tmp/gc_k$K/summary.json'))['metrics']; [print(k, m[k][-1] if isinstance(m[k], list) and m[k] else m[k]) for k in ('discharged_soil_kg', 'discharged_water_kg', 'cavity_width_m', 'surface_settlement_m') if k in m]"
done
ls -la $OUT $OUT/*/
step done
