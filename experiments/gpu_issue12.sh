#!/bin/bash
# One GPU call for issues 12 and 14 (session 6): the closed-loop table over 1000 trials per set and
# σ with `jvs reproduce --modern`'s settings, the noise × focal-error map, and the worst-case search
# against margin-filtered random search on the MJX arm. Needs the mujoco 3.17 py3.12 wheels in the
# ignored .whl/ folder (the device README); through the device tool, carrying .whl:
#   bash experiments/gpu_issue12.sh
export PYTHONUNBUFFERED=1
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl || exit 1
R=$PWD
export PYTHONPATH=/tmp/site:$R
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/nvsmi.txt
END=$((SECONDS+${BUDGET:-560}))
stage() { local name=$1 t=$2; shift 2; local left=$((END-SECONDS)); [ $t -gt $left ] && t=$left; [ $t -lt 5 ] && { echo "=== $name skipped (no time)"; return; }; echo "=== $name $(date -u +%T) $*" | tee -a $OUT/all.log; timeout $t "$@" 2>&1 | grep -v -i warning | tee -a $OUT/all.log; echo "=== $name rc=${PIPESTATUS[0]} $(date -u +%T)" | tee -a $OUT/all.log; }
stage wc_mjx 360 python3 experiments/worst_case_bench.py --seeds 5 --budget 40 --steps 50 --starts 64 --batch 4096 --compile-once --set plant.kind=mjx_arm --out $OUT/worst_case_bench_mjx.png --json $OUT/worst_case_bench_mjx.json
stage table 150 python3 experiments/noise_closed_loop.py --trials 1000 --sigmas 0.5 0.25 1 0.1 0 --variants look_levels --block 1000
stage map 50 python3 experiments/noise_map.py run --out $OUT
echo done $(date -u +%T)
