#!/bin/bash
# One GPU call for issue 12 (session 6): the closed-loop table over 1000 trials per set and σ with
# jvs reproduce --modern's settings, the noise × focal-error map, and `jvs reproduce --modern`
# on the pure-JAX arm. Through the device tool, carrying nothing: bash experiments/gpu_issue12.sh
export PYTHONUNBUFFERED=1
R=$PWD
export PYTHONPATH=$R
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/nvsmi.txt
END=$((SECONDS+${BUDGET:-570}))
stage() { local name=$1 t=$2; shift 2; local left=$((END-SECONDS)); [ $t -gt $left ] && t=$left; [ $t -lt 5 ] && { echo "=== $name skipped (no time)"; return; }; echo "=== $name $(date -u +%T) $*" | tee -a $OUT/all.log; timeout $t "$@" 2>&1 | grep -v -i warning | tee -a $OUT/all.log; echo "=== $name rc=${PIPESTATUS[0]} $(date -u +%T)" | tee -a $OUT/all.log; }
stage table 250 python3 experiments/noise_closed_loop.py --trials 1000 --sigmas 0 0.1 0.25 0.5 1 --variants look_levels --block 1000
stage map 110 python3 experiments/noise_map.py run --out $OUT
stage reproduce_modern 220 python3 -c 'import sys; from jvs.cli import main; sys.exit(main(sys.argv[1:]))' reproduce --modern --trials 1000 --out /tmp/repro_modern
cp /tmp/repro_modern/report.md $OUT/reproduce_modern.md 2>/dev/null; cp /tmp/repro_modern/summary.json $OUT/reproduce_modern.json 2>/dev/null
echo done $(date -u +%T)
