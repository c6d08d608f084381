#!/usr/bin/env bash
# Trains the demo checkpoint: our recipe (OUR_RECIPE in gaafdex_core/model/config.py, every
# departure from the paper as its named option; P() 256 wide) on synthetic data (seed 0, 40
# per pair), 18 epochs, fp32 heads, the best epoch by validation loss exported as fp16 to
# checkpoints/demo/, then docs/model_eval.md and docs/model_eval.jpg. The paper's defaults
# (`gaafdex train` without options) measured 3.83 KLD against this recipe's 2.83 on the same
# test split (docs/model.md, "Retraining at full scale"). About an hour on the 2-core dev
# machine (measured in its parts).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
WORK=${WORK:-out/demo_training}
.venv/bin/gaafdex synth dataset --out "$WORK/data" --per-pair 40 --seed 0
.venv/bin/gaafdex train --data "$WORK/data" --out "$WORK/run" --epochs 18 --fp32 --seed 0 \
  --image-size 224 --resize 224 --batch-size 8 --optimizer adamw --lr 5e-4 --weight-decay 1e-4 \
  --concentration task --proto-space projected --part-select soft --func-rule first-extended \
  --roi-radius-px 13.44 --width 256 --no-norm --gesture-head mlp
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
