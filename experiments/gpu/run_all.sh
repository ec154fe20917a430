#!/usr/bin/env bash
# Every GPU row of jvs in one run of at most 9 minutes, all results in one folder (11 files):
#
#   bash experiments/gpu/run_all.sh OUT_DIR
#
# Stages, each under its own time limit (`timeout`), all under one total budget:
#   env         the card (nvidia-smi), Python, JAX, which packages import         -> run_all.log
#   kinematic   experiments/bench.py, kinematic plant at batch 65536 .. 1048576    -> throughput.md
#   profile     experiments/profile_loop.py: the kinematic row's loop at batch 262144, kernel
#               time per stage, source line and XLA operation (command buffers off) -> profile.md
#   map_cost    experiments/map_cost.py: the 10,000-calibration noisy map, fixed
#               blocks against the queue (Refill), compile included              -> throughput.md
#   mjx         experiments/bench.py, the MJX arm: Euler at 2 ms (20 substeps) and
#               implicitfast at 40 ms (1 substep per 40 ms period)                -> throughput.md
#   image       experiments/image_closed_loop.py: cost of image mode at 1024 trials,
#               the paper's three sets in image mode at 200 trials per set       -> image.md, image/sets.npz
#   noise_map   experiments/noise_map.py run + plot (paper and modern recipes)   -> noise_map/maps.npz, noise_map.png
#   kernels     the lane kernels of jvs.geometry.lanes (opt-in, JVS_KERNELS): the kinematic row at
#               batch 262144 with the H∞ Gram kernel (after profile), and, after noise_map,
#               experiments/gpu/check_kernels.py (each kernel against its XLA reference,
#               compile time)                                                       -> kernels.md
#   qr_tile     experiments/gpu/qr_tile.py: the eight-point F's 24 × 9 Householder R as one Pallas
#               kernel per tile of trials (a loop over the reflectors) against XLA's vmap and the
#               straight-line lane kernel, and the whole null vector so, each variant in its own
#               process under 60 s; the kinematic row with that kernel on
#               (JVS_KERNELS=null_vector_tile, jvs.geometry.tiles), and with H∞'s Gram eigenvector's
#               tile kernel too (gram_eigvec_tile)                                    -> qr_tile.md
#   commands    experiments/cold_warm.py: process wall time of `jvs run`, the 10,008-trial noisy map
#               and `jvs worst-case` on the MJX arm, each with the compile cache cold, then warm -> commands.md
#   certify     `jvs certify configs/certify_kinematic.yaml` as shipped (10,000 draws, six candidates,
#               the scale sweep, the worst-case search, the required calibration), timed with the
#               compile cache cold, then warm                                        -> certify.md
#   worst_case  experiments/worst_case_bench.py on the MJX arm (gradient search
#               against margin-filtered random search, --compile-once), up to 3
#               seeds, 70–90 s per method and seed (the MJX gradient compiles for
#               ~52 s on an H100), set from the time left; skipped when that leaves
#               under 70 s per method                                             -> worst_case_bench_mjx.{json,png}
# Every stage's stdout and stderr is also in OUT_DIR/run_all.log; a stage that fails or runs out
# of time is logged with its exit status and the next one runs.
#
# Python 3.12 wheels the GPU machine's image lacks, downloaded once (here, where PyPI is reachable)
# into the repository's ignored .whl/ folder, which must travel with the repository:
#
#   python3 -m pip download --only-binary=:all: --python-version 3.12 --implementation cp \
#       --platform manylinux2014_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_28_x86_64 \
#       --no-deps -d .whl mujoco==3.17.0 mujoco-mjx==3.17.0 etils trimesh absl-py glfw pyopengl \
#       websockets importlib_resources zipp optax==0.2.9
#
# (manylinux2014 alone finds no mujoco 3.17.0 or glfw wheel: they are tagged manylinux_2_27/_2_28;
# about 38 MB in all.) This script installs them with
#   python3 -m pip install --no-deps --target "$DEPS" .whl/*.whl
# and runs every stage with PYTHONPATH="$DEPS:<repository>". Without a .whl/ folder it uses the
# installed packages.
#
# Environment:
#   JVS_GPU_BUDGET  total seconds for the stages (default 520; the install comes before)
#   JVS_GPU_STAGES  the stages to run, of: env kinematic profile map_cost mjx image noise_map kernels qr_tile commands certify
#                   worst_case
#                   (default all)
#   JVS_GPU_WC_SEED_BUDGETS  the worst case's seconds per method for each seed (e.g. "300 90 90":
#                   seed 0 for 300 s, seeds 1 and 2 for 90 s; tables at 90 s and 300 s from the
#                   budget curves), in place of the budget-derived seeds and seconds
#   JVS_GPU_WC_METHODS  the worst case's methods (default gradient,random; one per call where
#                   a call's 10 minutes would not hold both)
#   JVS_GPU_COMMANDS  the commands stage's commands (default "run map10k worst_case_mjx")
#   JVS_GPU_SMOKE=1 every stage at a tiny size, with no limit of its own but the total budget (the
#                   worst case on the kinematic plant: the MJX arm's gradient compiles for minutes
#                   on a CPU): checks the stages on a CPU, one at a time there, e.g.
#                   JVS_GPU_SMOKE=1 JVS_GPU_WHEELS=none JVS_GPU_STAGES=kinematic \
#                       bash experiments/gpu/run_all.sh /tmp/smoke
#   JVS_GPU_WHEELS  the folder of wheels (default .whl; one without wheels: none installed)
#   DEPS            where the wheels go (default /tmp/jvs_deps)
#   PYTHON          the interpreter (default python3)
set -u

if [ $# -ne 1 ]; then
    echo "usage: bash experiments/gpu/run_all.sh OUT_DIR" >&2
    exit 2
fi
OUT=$(mkdir -p "$1" && cd "$1" && pwd) || { echo "run_all.sh: cannot create OUT_DIR '$1'" >&2; exit 2; }
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$REPO" || exit 2
PY=${PYTHON:-python3}
DEPS=${DEPS:-/tmp/jvs_deps}
SMOKE=${JVS_GPU_SMOKE:-0}
STAGES=" ${JVS_GPU_STAGES:-env kinematic profile map_cost mjx image noise_map kernels qr_tile commands certify worst_case} "
for s in $STAGES; do
    case $s in
    env | kinematic | profile | map_cost | mjx | image | noise_map | kernels | qr_tile | commands | certify | worst_case) ;;
    *)
        echo "run_all.sh: JVS_GPU_STAGES: unknown stage '$s' (env kinematic profile map_cost mjx image noise_map kernels qr_tile commands certify worst_case)" >&2
        exit 2
        ;;
    esac
done
LOG="$OUT/run_all.log"
: >"$LOG"
export PYTHONUNBUFFERED=1
export MPLBACKEND=Agg

note() { echo "$*" | tee -a "$LOG"; }
want() { [[ $STAGES == *" $1 "* ]]; }

WHEELS=${JVS_GPU_WHEELS:-.whl}
if compgen -G "$WHEELS/*.whl" >/dev/null; then
    note "=== install $(ls "$WHEELS"/*.whl | wc -l) wheels from $WHEELS into $DEPS"
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$DEPS" "$WHEELS"/*.whl \
        >>"$LOG" 2>&1 || { note "pip install failed (see $LOG)"; exit 1; }
    export PYTHONPATH="$DEPS:$REPO${PYTHONPATH:+:$PYTHONPATH}"
else
    note "=== no wheels in $WHEELS: the installed packages"
    export PYTHONPATH="$REPO${PYTHONPATH:+:$PYTHONPATH}"
fi

END=$((SECONDS + ${JVS_GPU_BUDGET:-520}))

# stage NAME SECONDS FILE CMD...: CMD under `timeout`, its stdout appended to $OUT/FILE (FILE "-":
# none), the log and the terminal, its stderr to the log; SECONDS is capped by the budget left.
stage() {
    local name=$1 t=$2 file=$3
    shift 3
    local left=$((END - SECONDS))
    ((t > left || SMOKE == 1)) && t=$left
    if ((t < 10)); then
        note "=== $name skipped: $left s of the budget left"
        return 0
    fi
    note "=== $name $(date -u +%T) (limit $t s): $*"
    local start=$SECONDS dest=/dev/null
    [ "$file" = - ] || dest="$OUT/$file"
    timeout -k 10 "$t" "$@" 2>>"$LOG" | tee -a "$dest" "$LOG"
    local rc=${PIPESTATUS[0]}
    local why=""
    ((rc == 124 || rc == 137)) && why=", stopped at its time limit"
    note "=== $name rc=$rc after $((SECONDS - start)) s$why"
}

if [ "$SMOKE" = 1 ]; then
    KIN=(--batches 64 --steps 3 --repeats 1)
    PROF=(--batch 64 --steps 3)
    KERN=(--batches 64 --steps 3 --repeats 1)
    CHECK=(--batch 64)
    MJX=(--batches 8 --steps 2 --repeats 1)
    MJX1=(--batches 8 --steps 2 --repeats 1)
    COST=(--trials 2 --steps 2)
    MAPCOST=(--per-cell 1 --max-steps 4 --block 8 --chunk 36)
    SETS=(--trials 2 --max-steps 4)
    MAP=(--nx 2 --ny 2 --per-cell 1 --sigma-max 0.5)
    WC=(--steps 3 --starts 2 --batch 4 --screen 4 --scales 2)
    WC_SEEDS=1
    WC_PLANT=()
    WC_PER_MIN=2
    WC_PER_MAX=4
    CMDS=(--only run)
    CERT=(study.draws=16 study.scale_draws=16 "study.laws=[ibvs]" worst_case.laws=none required.points=1)
else
    KIN=(--batches 65536 262144 1048576 --steps 20 --repeats 3)
    PROF=(--batch 262144 --steps 20)
    KERN=(--batches 262144 --steps 20 --repeats 3)
    CHECK=(--batch 262144)
    MJX=(--batches 65536 --steps 20 --repeats 2)
    MJX1=(--batches 65536 262144 --steps 20 --repeats 3)
    COST=(--trials 1024 --steps 20)
    MAPCOST=(--per-cell 278 --block 2048 --chunk 10008)
    SETS=(--trials 200)
    MAP=()
    WC=(--steps 50 --batch 4096 --starts 256 --screen 4096 --screen-batch 4096 --proxy auto --ascent-share 0.15 --scales 8)
    WC_SEEDS=3
    WC_PLANT=(--set plant.kind=mjx_arm)
    # the MJX arm's gradient compiles for ~52 s on an H100: a budget below that leaves it no result
    WC_PER_MIN=70
    WC_PER_MAX=90
    read -r -a CMDS <<<"--only ${JVS_GPU_COMMANDS:-run map10k worst_case_mjx}"
    CERT=()
fi

export PY REPO
env_report() {
    nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv 2>&1 || echo "no nvidia-smi"
    "$PY" - <<'EOF'
import importlib
import platform

import jax

print(f"Python {platform.python_version()}, JAX {jax.__version__}, devices {jax.devices()}")
for name in ("jvs", "mujoco", "mujoco.mjx", "optax", "scipy", "matplotlib", "yaml", "tqdm"):
    try:
        mod = importlib.import_module(name)
        print(f"{name} {getattr(mod, '__version__', '')} from {getattr(mod, '__file__', '?')}")
    except Exception as e:  # noqa: BLE001 - report every missing package, not only the first
        print(f"{name}: MISSING ({type(e).__name__}: {e})")
EOF
    git -C "$REPO" log -1 --format='commit %H %cd' 2>/dev/null || true
}

note "=== jvs GPU rows $(date -u +%F' '%T) UTC, smoke=$SMOKE, budget ${JVS_GPU_BUDGET:-520} s, out $OUT"
export -f env_report
want env && stage env 60 - bash -c env_report

if want kinematic; then
    stage kinematic 70 throughput.md "$PY" experiments/bench.py --plants kinematic "${KIN[@]}"
fi
if want profile; then
    XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=" stage profile 60 profile.md "$PY" \
        experiments/profile_loop.py --recipe default --noise 0.1 --rollout early_exit "${PROF[@]}" --top 25
fi
if want kernels; then
    JVS_KERNELS=gram_eigvec stage kernels_bench 60 kernels.md "$PY" experiments/bench.py --plants kinematic "${KERN[@]}"
fi
if want map_cost; then
    stage map_cost 120 throughput.md "$PY" experiments/map_cost.py "${MAPCOST[@]}"
fi
if want mjx; then
    stage mjx_euler_2ms 50 throughput.md "$PY" experiments/bench.py --plants mjx_arm "${MJX[@]}"
    stage mjx_implicitfast_40ms 50 throughput.md "$PY" experiments/bench.py --plants mjx_arm "${MJX1[@]}" \
        --physics-dt 0.04 --integrator implicitfast
fi

if want image; then
    stage image_cost 35 image.md "$PY" experiments/image_closed_loop.py cost "${COST[@]}"
    stage image_sets 130 image.md "$PY" experiments/image_closed_loop.py sets "${SETS[@]}" --out "$OUT/image"
fi

if want noise_map; then
    stage noise_map 70 - "$PY" experiments/noise_map.py run --out "$OUT/noise_map" "${MAP[@]}"
    if [ -f "$OUT/noise_map/maps.npz" ]; then
        stage noise_map_plot 30 - "$PY" experiments/noise_map.py plot --out "$OUT/noise_map" --figure "$OUT/noise_map.png"
    fi
fi

if want commands; then
    stage commands 300 commands.md "$PY" experiments/cold_warm.py "${CMDS[@]}"
fi
if want certify; then
    # twice, each into a fresh folder: the compile cache cold (a folder of its own), then warm
    certify_timed() {
        local t0=$SECONDS which=$1
        shift
        local out=/tmp/jvs_certify_$which
        rm -rf "$out"
        JVS_CACHE_DIR=/tmp/jvs_certify_cache "$PY" -m jvs.cli certify configs/certify_kinematic.yaml "$@" --out "$out" \
            2>"$out.err"
        local rc=$?
        grep "jvs certify: " "$out.err" | tail -150
        echo "jvs certify configs/certify_kinematic.yaml $* ($which cache): exit $rc, $((SECONDS - t0)) s wall"
        [ -f "$out/summary.json" ] && "$PY" -c "import json; s = json.load(open('$out/summary.json')); print(s['verdict'])"
    }
    export -f certify_timed
    rm -rf /tmp/jvs_certify_cache
    stage certify_cold 300 certify.md bash -c 'certify_timed cold "$@"' _ "${CERT[@]}"
    stage certify_warm 200 certify.md bash -c 'certify_timed warm "$@"' _ "${CERT[@]}"
fi

if want qr_tile; then  # each variant in its own process: a compile that runs away costs its 60 s only
    for variant in "xla_null" "null 16 4" "xla_gram" "gram 16 4"; do
        # shellcheck disable=SC2086  # the variant's words are its arguments
        stage "qr_tile_${variant// /_}" 60 qr_tile.md "$PY" experiments/gpu/qr_tile.py $variant
    done
    # the kinematic row with the eight-point null vector's tile kernel on (jvs.geometry.tiles), then with H∞'s too
    JVS_KERNELS=null_vector_tile stage qr_tile_loop 90 qr_tile.md "$PY" experiments/bench.py --plants kinematic "${KERN[@]}"
    JVS_KERNELS=null_vector_tile,gram_eigvec_tile stage qr_tile_loop_both 90 qr_tile.md "$PY" experiments/bench.py \
        --plants kinematic "${KERN[@]}"
    for variant in "xla" "tile 16 4" "null 32 8" "gram 32 8" "tile 32 8" "tile 8 4" "lanes 3"; do
        # shellcheck disable=SC2086
        stage "qr_tile_${variant// /_}" 60 qr_tile.md "$PY" experiments/gpu/qr_tile.py $variant
    done
fi

if want kernels; then  # the check last but the worst case: Triton compiles the F kernel for minutes
    stage kernels_check 150 kernels.md "$PY" experiments/gpu/check_kernels.py "${CHECK[@]}"
fi

# The worst case last: it takes what is left. Seconds per method and seed so that every seed fits
# (seeds × 2 methods, plus 40 s for imports and the figure), at most WC_PER_MAX; fewer seeds where
# WC_PER_MIN would not fit them all.
left=$((END - SECONDS))
seeds=$WC_SEEDS
while ((seeds > 1 && (left - 40) / (2 * seeds) < WC_PER_MIN)); do
    seeds=$((seeds - 1))
done
per=$(((left - 40) / (2 * seeds)))
((per > WC_PER_MAX)) && per=$WC_PER_MAX
WC_METHODS=${JVS_GPU_WC_METHODS:-gradient,random}
if ! want worst_case; then
    :
elif [ -n "${JVS_GPU_WC_SEED_BUDGETS:-}" ]; then
    read -r -a budgets <<<"$JVS_GPU_WC_SEED_BUDGETS"
    tag=${WC_METHODS//,/_}
    stage worst_case "$left" - "$PY" experiments/worst_case_bench.py --seeds "${#budgets[@]}" "${WC[@]}" \
        --seed-budgets "${budgets[@]}" --at 90 300 --methods "$WC_METHODS" --compile-once "${WC_PLANT[@]}" \
        --out "$OUT/worst_case_$tag.png" --json "$OUT/worst_case_$tag.json"
elif ((per < WC_PER_MIN)); then
    note "=== worst_case skipped: $left s left, under $WC_PER_MIN s per method for one seed"
else
    stage worst_case "$left" - "$PY" experiments/worst_case_bench.py --seeds "$seeds" "${WC[@]}" --budget "$per" \
        --compile-once "${WC_PLANT[@]}" --out "$OUT/worst_case_bench_mjx.png" --json "$OUT/worst_case_bench_mjx.json"
fi

note "=== done $(date -u +%T), $((SECONDS)) s in all; files:"
(cd "$OUT" && find . -type f | sort | tee -a "$LOG")
