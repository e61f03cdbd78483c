#!/bin/bash
# One full `python tools/bench.py` run on the device (every group, memory included), JSON under $OUT,
# written after each group. Same two-call pattern as tools/gpu_pending.sh (run 2: this script).
export PYTHONUNBUFFERED=1
export PYTHONPATH=$PWD:$PWD/tools:$PYTHONPATH
timeout ${BUDGET:-540} python3 tools/bench.py --out $OUT --only neighbors,dem,warp_examples,isph,coupled,memory 2>&1 \
  | grep -v "^Module\|^Warp\|^   "
