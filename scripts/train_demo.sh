#!/usr/bin/env bash
# Reproduces the demo checkpoint and its evaluation: synthetic data (seed 0, 40 per pair),
# 12 epochs of fp32 heads 256 wide (as shipped) on the CPU with the embedded backbone, the
# best epoch (by test KLD) exported as fp16 to checkpoints/demo/, then docs/model_eval.md and
# docs/model_eval.jpg.
# About 20 minutes on the 2-core dev machine (data 6, features 3, training 5, evaluation 1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
WORK=${WORK:-out/demo_training}
.venv/bin/gaafdex synth dataset --out "$WORK/data" --per-pair 40 --seed 0
.venv/bin/gaafdex train --data "$WORK/data" --out "$WORK/run" --epochs 12 --width 256 --fp32 --batch-size 8 --seed 0
.venv/bin/python - "$WORK/run/best" <<'PY'
import sys
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint, save_checkpoint
ck = load_checkpoint(sys.argv[1])
meta = {k: v for k, v in ck.meta.items() if k in ("epoch", "best_kld", "metrics", "train_config")}
save_checkpoint(DEMO_CHECKPOINT, ck.heads, backbone=ck.backbone, image_size=ck.image_size,
                meta=meta, half=True)
print("exported", DEMO_CHECKPOINT)
PY
# evaluated on a fresh synthetic test split (another seed than training)
.venv/bin/gaafdex synth dataset --out "$WORK/eval" --per-pair 12 --seed 777 --splits test
.venv/bin/gaafdex evaluate --data "$WORK/eval" --json "$WORK/eval.json" \
  --grid docs/model_eval.jpg | tee docs/model_eval.md
