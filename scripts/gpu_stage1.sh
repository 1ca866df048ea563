#!/usr/bin/env bash
# Stage 1 of LAS2-S on a GPU machine in one call of at most 9 minutes (preset las2:gpu-stage1-s).
#
#   bash scripts/gpu_stage1.sh OUT_DIR [MINUTES]        # MINUTES of training (default 7), then OUT_DIR holds
#                                                       # run/last.pt, run/last.safetensors, run/metrics.jsonl,
#                                                       # las2_s_stage1.safetensors (fp16) and report.json
#
# It uses the machine's own Python and PyTorch (a CUDA build must already be installed; nothing is downloaded) and
# runs las2 from this checkout. Scenes are rendered on the CPU cores by the data loader. Without a SceneFlow
# folder under $LAS2_DATA (default: ./shared/data, then ../shared/data) the preset trains on procedural scenes only.
# Stages 2 and 3 continue on any machine from OUT_DIR/run/last.safetensors.
# DEVICE=cpu runs the same steps on the CPU at batch 2 (a check of the script itself, not a training run).
set -euo pipefail
OUT_DIR=${1:?usage: bash scripts/gpu_stage1.sh OUT_DIR [MINUTES]}
MINUTES=${2:-7}
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
mkdir -p "$OUT_DIR"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
if [ -z "${LAS2_DATA:-}" ]; then
  for d in shared/data ../shared/data; do [ -d "$d" ] && export LAS2_DATA=$(cd "$d" && pwd) && break; done
fi
overrides=()
if [ -z "${LAS2_DATA:-}" ] || [ ! -d "$LAS2_DATA/SceneFlow" ]; then
  export LAS2_DATA=${LAS2_DATA:-/nonexistent}
  overrides+=("data.train=[{name: synthetic, num_samples: 200000, height: 256, width: 512, seed: 11, hard_cases: true}]")
fi
if [ "${DEVICE:-cuda}" = cpu ]; then
  overrides+=(device=cpu amp=none batch.total=2 batch.per_device=2 data.num_workers=1 val.every=0)
else
  "$PY" -c 'import torch; assert torch.cuda.is_available(), "no CUDA device: this script is for a GPU machine";
print("torch", torch.__version__, "on", torch.cuda.get_device_name(0), flush=True)'
fi
start=$(date +%s)
"$PY" -m las2.cli train las2:gpu-stage1-s "${overrides[@]}" --out "$OUT_DIR/run" --max-minutes "$MINUTES" \
  2>&1 | tee "$OUT_DIR/train.log"
"$PY" -m las2.train.release "$OUT_DIR/run/last.safetensors" "$OUT_DIR/las2_s_stage1.safetensors" --model las2-s
"$PY" - "$OUT_DIR" "$start" <<'PY'
import json, sys, time
from pathlib import Path
out, start = Path(sys.argv[1]), float(sys.argv[2])
rows = [json.loads(l) for l in (out / "run" / "metrics.jsonl").read_text().splitlines() if l.strip()]
train = [r for r in rows if "loss" in r]
val = [r for r in rows if any(k.startswith("val") or "synthetic-val" in k for k in r)]
report = {
    "steps": train[-1]["step"] if train else 0,
    "wall_s": round(time.time() - start, 1),
    "last_loss": train[-1]["loss"] if train else None,
    "steps_per_s": train[-1].get("steps_per_s") if train else None,
    "validation": val[-1] if val else None,
}
(out / "report.json").write_text(json.dumps(report, indent=2))
print(json.dumps(report))
PY
