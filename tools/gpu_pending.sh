#!/bin/bash
# The GPU measurements pending since session 6 (bench/NOTES.md, "The GPU run that checks sessions 6-8"), as
# one device call: each benchmark its own process and JSON file under $OUT, so a deadline loses only the
# one in flight. BUDGET (s, default 585) caps the whole script. Optional baseline: a `git archive 45001d4`
# tree unpacked in gpu_base/ (git-ignored, carried) is benchmarked too when present.
#   run 1: carry [".gpuwarp/gw.sh", ".gpuwarp/part-aa"]  command: source .gpuwarp/gw.sh
#   run 2: carry [".gpuwarp/gw.sh", ".gpuwarp/part-ab", "gpu_base"]
#          command: source .gpuwarp/gw.sh >/dev/null 2>&1; bash tools/gpu_pending.sh
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:$PWD/tools:$PYTHONPATH
T0=$(date +%s); BUDGET=${BUDGET:-585}
lim(){ local left=$((BUDGET - ($(date +%s)-T0))); [ $left -gt $1 ] && echo $1 || echo $((left>5?left-5:1)); }
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1 | tr ' ' '_')
echo "card $CARD"; D=$(date +%F)
step(){ echo "== $(( $(date +%s)-T0 )) s: $*"; }
B="python3 tools/bench.py --out $OUT --coupled-skip-n20"
step isph
timeout $(lim 120) $B --only isph --sizes 1000000,4000000 --isph-cg multigrid,fused --tag gpu-$CARD-$D-isph 2>&1 | grep "isph\|failed\|Error"
step coupled default+jacobi
timeout $(lim 150) $B --only coupled --coupled-variants jacobi --tag gpu-$CARD-$D-coupled 2>&1 | grep "wall s per\|failed\|Error"
step coupled persistent overlap contactsolve
timeout $(lim 110) $B --only coupled --coupled-variants persistent,overlap,contactsolve --tag gpu-$CARD-$D-coupled-b 2>&1 | grep "wall s per\|failed\|Error"
step gpu-only tests
timeout $(lim 70) python3 -m pytest -q -x tests/test_isph.py tests/test_coupling.py tests/test_multigrid.py -k "beside or on_cuda" 2>&1 | tail -3
step baseline 45001d4
[ -d gpu_base ] && (cd gpu_base && PYTHONPATH=$PWD:$PWD/tools timeout $(lim 70) python3 tools/bench.py --out $OUT --only coupled \
  --coupled-skip-n20 --tag gpu-$CARD-$D-base45001d4-coupled 2>&1 | grep "wall s per\|failed\|Error")
step isph small
timeout $(lim 40) $B --only isph --sizes 100000 --isph-cg multigrid,fused,persistent --tag gpu-$CARD-$D-isph-small 2>&1 | grep "isph\|failed"
step caps
timeout $(lim 90) $B --only coupled --coupled-variants maxreg80,unroll16 --tag gpu-$CARD-$D-caps 2>&1 | grep "wall s per\|failed\|Error"
step done
