#!/usr/bin/env bash
# Trains the demo checkpoint with the paper's defaults (TrainConfig: 512 → random 448 crops,
# SGD, P() 384 wide with BatchNorm, LOCATE's PartSelect, FuncExtract's two equations) on
# synthetic data (seed 0, 40 per pair), 12 epochs, fp32 heads, the best epoch by validation
# loss exported as fp16 to checkpoints/demo/, then docs/model_eval.md and docs/model_eval.jpg.
# About 3½ hours on the 2-core dev machine (518-px features ≈ 1.4 s a view, training ≈ 3.8
# images/s); the checkpoint shipped now predates this recipe (docs/model.md, "The demo
# checkpoint").
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
WORK=${WORK:-out/demo_training}
.venv/bin/gaafdex synth dataset --out "$WORK/data" --per-pair 40 --seed 0
.venv/bin/gaafdex train --data "$WORK/data" --out "$WORK/run" --epochs 12 --fp32 --seed 0
.venv/bin/python - "$WORK/run/best" <<'PY'
import sys
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint, save_checkpoint
ck = load_checkpoint(sys.argv[1])
meta = {k: v for k, v in ck.meta.items()
        if k in ("epoch", "best_val_loss", "val_loss", "metrics", "train_config")}
save_checkpoint(DEMO_CHECKPOINT, ck.heads, backbone=ck.backbone, image_size=ck.image_size,
                meta=meta, half=True)
print("exported", DEMO_CHECKPOINT)
PY
# evaluated on a fresh synthetic test split (another seed than training)
.venv/bin/gaafdex synth dataset --out "$WORK/eval" --per-pair 12 --seed 777 --splits test
.venv/bin/gaafdex evaluate --data "$WORK/eval" --json "$WORK/eval.json" \
  --grid docs/model_eval.jpg | tee docs/model_eval.md
