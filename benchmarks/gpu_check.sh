#!/usr/bin/env bash
# One GPU check of las2 (about 5-8 minutes on one H100/H200): installs the project, then
#   CUDA latency of LAS2-S/M/L/H at 384x1248 (fp32 / fp16 / bf16 autocast, eager; then torch.compile),
#   a few AMP training steps of LAS2-S (losses finite), one torchrun NCCL process, and
#   `las2 eval` of LAS2-S on the real-mix samples on CUDA against the CPU (|dEPE| <= 1e-2 px),
# and writes OUT/gpu_check.json (plus one JSON and one log per step).
#
# usage: bash benchmarks/gpu_check.sh OUT [DATA]
#   OUT   output folder (created)
#   DATA  folder holding MiddEval3/, ETH3D/, KITTI2015/ for the eval step (default ../shared/data; copy it
#         into the checkout when the machine does not have it, or the eval step is reported as skipped)
#
# Python: a torch with CUDA is required. If the machine's python3 already has a CUDA torch (GPU images
# usually do), the venv is made with --system-site-packages and las2 is installed without touching torch
# (no download needed); otherwise torch==2.13.0 is installed from the package index (which may be a CPU
# build: the environment step then fails with cuda_available=false).
set -u -o pipefail
OUT=${1:?usage: bash benchmarks/gpu_check.sh OUT [DATA]}
DATA=${2:-../shared/data}
HERE=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
cd "$HERE"
export PYTHONUNBUFFERED=1
log() { echo "[gpu_check $(date +%H:%M:%S)] $*"; }

VENV=${LAS2_GPU_VENV:-/tmp/las2-gpu-venv}
if python3 -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)" 2>/dev/null; then
    log "using the preinstalled CUDA torch: $(python3 -c 'import torch; print(torch.__version__)')"
    python3 -m venv --system-site-packages "$VENV"
    "$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation -e . >"$OUT/install.log" 2>&1 \
        || { log "install failed (see $OUT/install.log)"; exit 2; }
    # las2's own small dependencies, only where missing (no index may be reachable)
    "$VENV/bin/python" -c "import numpy, safetensors, PIL, tqdm, yaml, skimage" 2>/dev/null \
        || "$VENV/bin/python" -m pip install -q numpy safetensors pillow tqdm pyyaml scikit-image >>"$OUT/install.log" 2>&1
else
    log "no CUDA torch preinstalled: installing torch==2.13.0 from the package index"
    python3 -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q torch==2.13.0 -e . >"$OUT/install.log" 2>&1 \
        || { log "install failed (see $OUT/install.log)"; exit 2; }
fi
PY="$VENV/bin/python"
STEP="$PY benchmarks/gpu_check.py"

run_step() {  # run_step NAME SECONDS COMMAND...
    local name=$1 limit=$2
    shift 2
    log "$name (limit ${limit}s)"
    timeout "$limit" "$@" >"$OUT/$name.log" 2>&1
    local rc=$?
    [ $rc -eq 124 ] && log "$name hit its ${limit}s limit (partial results kept where the step writes them)"
    tail -n 2 "$OUT/$name.log"
    return 0
}

run_step environment 60 $STEP environment --out "$OUT"
run_step latency 150 $STEP latency --out "$OUT" --warmup 10 --runs 30
run_step latency_compile 200 $STEP latency --out "$OUT" --name latency_compile --compile-only --warmup 5 --runs 20
run_step train 60 $STEP train --out "$OUT" --steps 5 --amp bf16
run_step nccl 60 $PY -m torch.distributed.run --standalone --nproc_per_node 1 benchmarks/gpu_check.py nccl --out "$OUT"
run_step eval 120 $STEP eval --out "$OUT" --data "$DATA"
$STEP report --out "$OUT"
log "report: $OUT/gpu_check.json"
