#!/bin/bash
# The GPU measurements still pending (bench/NOTES.md), as one device call: each benchmark its own process
# and JSON file under $OUT, so a deadline loses only the one in flight. BUDGET (s, default 560) caps the
# whole script. Optional baseline: a `git archive <commit>` tree unpacked in gpu_base/ (git-ignored,
# carried) is benchmarked in the same call when present.
#   run 1: carry [".gpuwarp/gw.sh", ".gpuwarp/part-aa"]  command: source .gpuwarp/gw.sh
#   run 2: carry [".gpuwarp/gw.sh", ".gpuwarp/part-ab", "gpu_base"]
#          command: source .gpuwarp/gw.sh >/dev/null 2>&1; bash tools/gpu_pending.sh
export PYTHONUNBUFFERED=1
BASEPATH=$PYTHONPATH
export PYTHONPATH=$PWD:$PWD/tools:$BASEPATH
T0=$(date +%s); BUDGET=${BUDGET:-560}
lim(){ local left=$((BUDGET - ($(date +%s)-T0))); [ $left -gt $1 ] && echo $1 || echo $((left>5?left-5:1)); }
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1 | tr ' ' '_')
echo "card $CARD"; D=$(date +%F)
step(){ echo "== $(( $(date +%s)-T0 )) s: $*"; }
B="python3 tools/bench.py --out $OUT --coupled-skip-n20"
step gpu-only tests
timeout $(lim 90) python3 -m pytest -q -rf --tb=line tests/test_isph.py tests/test_multigrid.py -k "on_cuda" 2>&1 | tail -6
step isph: v / hybrid / Jacobi at 4e5, 1e6, 4e6
timeout $(lim 120) $B --only isph --sizes 400000,1000000,4000000 --isph-cg multigrid,hybrid,fused --tag gpu-$CARD-$D-isph 2>&1 | grep "isph\|failed\|Error"
step isph: the one-thread-per-cell Galerkin product at 4e6
timeout $(lim 40) $B --only isph --sizes 4000000 --isph-cg hybrid+cellgalerkin --tag gpu-$CARD-$D-isph-cellgalerkin 2>&1 | grep "isph\|failed\|Error"
step baseline isph without the list
[ -d gpu_base ] && (cd gpu_base && PYTHONPATH=$PWD:$PWD/tools:$BASEPATH timeout $(lim 50) python3 tools/bench.py --out $OUT --only isph \
  --sizes 4000000 --isph-cg multigrid,hybrid --tag gpu-$CARD-$D-base-isph 2>&1 | grep "isph\|failed\|Error")
step coupled: auto, persistent
timeout $(lim 80) $B --only coupled --coupled-variants persistent --tag gpu-$CARD-$D-coupled 2>&1 | grep "wall s per\|failed\|Error"
step baseline coupled without the list
[ -d gpu_base ] && (cd gpu_base && PYTHONPATH=$PWD:$PWD/tools:$BASEPATH timeout $(lim 50) python3 tools/bench.py --out $OUT --only coupled \
  --coupled-skip-n20 --tag gpu-$CARD-$D-base-coupled 2>&1 | grep "wall s per\|failed\|Error")
step the main job at seed, 1 simulated second, outputs on
timeout $(lim 60) python3 -m warp_sphdem run ground-collapse --resolution seed --end-time 1 --out /tmp/gc_seed 2>&1 | tail -2
cp /tmp/gc_seed/summary.json $OUT/ground-collapse-seed-1s-summary.json 2>/dev/null
step dem at 4e6
timeout $(lim 50) $B --only dem --sizes 4000000 --tag gpu-$CARD-$D-dem 2>&1 | grep "dem\|failed\|Error"
step memory: the largest scene of each kind that fits
timeout $(lim 200) $B --only memory --tag gpu-$CARD-$D-memory 2>&1 | grep "memory\|failed\|Error"
step done
