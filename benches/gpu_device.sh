#!/usr/bin/env bash
# The GPU checks and throughput figures on a machine with a real GPU, in one call.
#
#   bash benches/gpu_device.sh [OUT_DIR]      (default: $OUT, else ./gpu-device-results)
#
# 1. builds the release binary and the test binaries;
# 2. runs the GPU equivalence tests (`tests/engines.rs` instantiates every engine test for
#    cpu_f64, cpu_lanes, cpu_f32 and gpu; `tests/lanes.rs`, the lane engine bit for bit
#    against the scalar one; `tests/gpu_engine.rs`, with the pipeline cache on disk; the
#    shader-kernel unit tests) with PROMP_REQUIRE_GPU=1, so a missing adapter fails instead
#    of skipping;
# 3. runs `promp-rollout bench` on the quad pendulum, analytic and weighted, from 200 to
#    1 000 000 rollouts on the GPU (CPU lanes, CPU scalar and weighted: to 200 000), and
#    writes each as JSON;
# 4. draws the scaling curves (`bench --plot`: rollouts, links, stored samples; scalar, lanes
#    and GPU side by side) into OUT_DIR/plot;
# 5. times a first and a second `batch-eval --backend gpu` process on an empty pipeline
#    cache directory (the warm start of src/engine/gpu/disk_cache.rs);
# 6. records `nvidia-smi`, the CPU and the commit (`machine.txt`); the adapter wgpu chose is
#    in `batch-eval-gpu.json` ("adapter").
#
# Smoke test on lavapipe (passed here on 2026-12-22, exit 0: 5 min to build, 2 min of tests,
# 4.5 min for the plot, 1 min for the rest, on 2 cores):
#   ANALYTIC=200 ANALYTIC_CPU=200 WEIGHTED=200 DOUBLE=200 PLOT=64 bash benches/gpu_device.sh /tmp/d
# Expected on a 16-core machine with a GPU: ~2 min to build, ~1 min of tests, ~6 min of benches
# (run it with a 600 s limit).
#
# Each stage writes its log under OUT_DIR and the script goes on after a failure, so one call
# returns everything there is; the exit status is that of the first failed stage.
set -u
OUT_DIR=${1:-${OUT:-gpu-device-results}}
mkdir -p "$OUT_DIR"
cd "$(dirname "$0")/.."
export PROMP_REQUIRE_GPU=1
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
status=0
stage() { # name command...
  local name=$1; shift
  local t0=$SECONDS
  echo "== $name: $*" | tee -a "$OUT_DIR/stages.log"
  if "$@" >"$OUT_DIR/$name.log" 2>&1; then
    echo "   ok in $((SECONDS - t0)) s" | tee -a "$OUT_DIR/stages.log"
  else
    local rc=$?
    echo "   FAILED (exit $rc) in $((SECONDS - t0)) s; tail:" | tee -a "$OUT_DIR/stages.log"
    tail -20 "$OUT_DIR/$name.log" | tee -a "$OUT_DIR/stages.log"
    [ $status -eq 0 ] && status=$rc
  fi
}

{
  git rev-parse HEAD 2>/dev/null || echo "no git"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || echo "no nvidia-smi"
  nproc
  grep -m1 "model name" /proc/cpuinfo
} >"$OUT_DIR/machine.txt" 2>&1

stage build cargo build --release --all-targets
stage test-engines cargo test --release --test engines --test lanes --test gpu_engine
stage test-kernels cargo test --release --lib engine::gpu
BIN=target/release/promp-rollout
# Batch sizes; override to smoke-test the script on a software adapter.
ANALYTIC=${ANALYTIC:-200,2000,20000,200000,1000000}
ANALYTIC_CPU=${ANALYTIC_CPU:-200,2000,20000,200000}
WEIGHTED=${WEIGHTED:-200,2000,20000,200000}
DOUBLE=${DOUBLE:-400,4000}
PLOT=${PLOT:-200,2000,20000,200000}
# The CPU side of the comparison stops at 200 000 rollouts (1 000 000 analytic quad rollouts
# take ~6 min on 16 cores); the weighted model is queried on the CPU on both backends (twice
# per step with the shadow PD reference), so its largest batch is 200 000.
stage bench-quad-analytic-gpu sh -c "$BIN bench --system quad-pendulum --model analytic --backend gpu \
  --rollouts $ANALYTIC --json > '$OUT_DIR/bench-quad-analytic-gpu.json'"
stage bench-quad-analytic-cpu sh -c "$BIN bench --system quad-pendulum --model analytic --backend cpu \
  --rollouts $ANALYTIC_CPU --json > '$OUT_DIR/bench-quad-analytic-cpu.json'"
stage bench-quad-analytic-cpu-scalar sh -c "$BIN bench --system quad-pendulum --model analytic --backend cpu-scalar \
  --rollouts $ANALYTIC_CPU --json > '$OUT_DIR/bench-quad-analytic-cpu-scalar.json'"
stage bench-quad-weighted sh -c "$BIN bench --system quad-pendulum --model weighted --backend both \
  --rollouts $WEIGHTED --json > '$OUT_DIR/bench-quad-weighted.json'"
stage bench-double-weighted sh -c "$BIN bench --system double-pendulum --model weighted --backend both \
  --rollouts $DOUBLE --json > '$OUT_DIR/bench-double-weighted.json'"
stage batch-eval-gpu sh -c "/usr/bin/time -v $BIN batch-eval --backend gpu --out '$OUT_DIR/batch-eval-gpu' --json \
  > '$OUT_DIR/batch-eval-gpu.json'"
stage plot $BIN bench --plot "$OUT_DIR/plot" --backend all --rollouts "$PLOT"
rm -rf "$OUT_DIR/pipeline-cache"
for i in 1 2; do
  stage "gpu-process-$i" sh -c "PROMP_ROLLOUT_PIPELINE_CACHE='$OUT_DIR/pipeline-cache' /usr/bin/time -f '%e s wall' \
    $BIN batch-eval --backend gpu --out '$OUT_DIR/gpu-process-$i' --json > '$OUT_DIR/gpu-process-$i.json'"
done
ls -l "$OUT_DIR/pipeline-cache" >>"$OUT_DIR/stages.log" 2>&1
echo "exit $status" | tee -a "$OUT_DIR/stages.log"
exit $status
