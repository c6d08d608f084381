#!/usr/bin/env bash
# Trains the demo checkpoint in five stages, then exports it (fp16, checkpoints/demo/) and writes
# docs/model_eval.md and docs/model_eval.jpg:
# 1. our recipe (OUR_RECIPE in gaafdex_core/model/config.py, every departure from the paper as
#    its named option; P() 256 wide) on plain synthetic data (seed 0, 40 per pair), 18
#    epochs, fp32 heads, the best epoch by validation loss;
# 2. fine-tuned from it (`--init`) for 4 epochs on that data together with a cluttered,
#    real-look set with the scanned YCB drill (seed 1, 16 per pair; issue 12), with the
#    paper's concentration loss (summed over the classes: it measured better than ours,
#    docs/model.md), the best epoch by validation loss, exported fp16 (as shipped until
#    2026-12-17);
# 3. fine-tuned from that for 3 epochs on the same data with 500 negative crops (candidates
#    that are not tools; outlier exposure, ours: docs/model.md), the best by validation loss;
# 4. fine-tuned from that for 3 epochs on the same data and negatives with the corrections of a
#    scripted review (app/scripted.py: 135 cluttered real-look scenes, 80 of them the scanned
#    drill; the tool's object chosen, wrong gestures and contacts corrected from the synthetic
#    truth) at weight 4, the best by validation loss. The operator is OPERATOR (a checkpoint
#    stem), by default the demo that the shipped one replaced, taken from the repository's
#    history (commit cbac996, sha256 3935c77f…): it made the shipped demo's corrections (the
#    same 179, checked), where the shipped demo itself, trained on these scenes, would correct
#    few (46) and its own stage 3 measured worse (docs/model.md, "Scripted corrections with
#    the corrected region").
# 5. fine-tuned from that on the real annotations of real_adapt (data/real/annotations.json,
#    GAAFDEX_SHARED) as corrections, by issue 33's ship rule (docs/real.md), the last epoch.
# The paper's defaults (`gaafdex train` without options) measured 3.83 KLD against 2.74 for
# this checkpoint on the same test split (docs/model.md, "Retraining at full scale"). About
# 2 hours on the 2-core dev machine (stages 1–2 about 1½ hours; stage 3's negatives 10 min,
# its new features and 3 epochs 21 min, measured 2026-12-17; stage 4 about 8 min).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
WORK=${WORK:-out/demo_training}
SCAN=benchmarks/scans/ycb_035_power_drill.yaml
# stage 4's scripted operator: the demo of commit cbac996 unless OPERATOR names another
OPERATOR_COMMIT=cbac996
OPERATOR=${OPERATOR:-$WORK/operator}
if [ "$OPERATOR" = "$WORK/operator" ]; then
  mkdir -p "$WORK"
  for ext in safetensors json; do
    if ! git show "$OPERATOR_COMMIT:checkpoints/demo/gaafdex_demo.$ext" > "$WORK/operator.$ext"; then
      echo "train_demo.sh: stage 4's operator is checkpoints/demo/gaafdex_demo.$ext as of commit" \
           "$OPERATOR_COMMIT, not in this clone's history (a shallow clone?): fetch it, or set" \
           "OPERATOR to a checkpoint stem" >&2
      exit 2
    fi
  done
fi
.venv/bin/gaafdex synth dataset --out "$WORK/data" --per-pair 40 --seed 0
# what both stages share (OUR_RECIPE but the concentration loss, P() 256 wide; resize = input
# size: no crop, the views squashed)
RECIPE=(--fp32 --seed 0 --image-size 224 --resize 224 --batch-size 8 --optimizer adamw
        --lr 5e-4 --weight-decay 1e-4 --proto-space projected --part-select soft
        --func-rule first-extended --roi-radius-px 13.44 --width 256 --no-norm
        --gesture-head mlp --kmeans-init k-means++ --kmeans-iters 20)
.venv/bin/gaafdex train --data "$WORK/data" --out "$WORK/run" --epochs 18 \
  --concentration task "${RECIPE[@]}"
# stage 2: the two sets side by side in one FAH folder (the second's files prefixed r_)
.venv/bin/gaafdex synth dataset --out "$WORK/real" --per-pair 16 --seed 1 --clutter 2 6 \
  --look real --scans "$SCAN"
rm -rf "$WORK/mix"
for src in data real; do
  prefix=""; [ "$src" = real ] && prefix=r_
  (cd "$WORK/$src" && find Seen/trainset -type f) | while read -r f; do
    mkdir -p "$WORK/mix/$(dirname "$f")"
    ln -s "$(realpath "$WORK/$src/$f")" "$WORK/mix/$(dirname "$f")/$prefix$(basename "$f")"
  done
done
cp -r "$WORK/data/Seen/testset" "$WORK/mix/Seen/testset"
.venv/bin/gaafdex train --data "$WORK/mix" --out "$WORK/fine_tune" --init "$WORK/run/best" \
  --epochs 4 --concentration all-classes "${RECIPE[@]}"
export_fp16() {  # checkpoint stem → an fp16 copy with the training metadata
  .venv/bin/python - "$1" "$2" <<'PY'
import sys
from gaafdex_core.model.checkpoint import load_checkpoint, save_checkpoint
ck = load_checkpoint(sys.argv[1])
meta = {k: v for k, v in ck.meta.items()
        if k in ("epoch", "best_val_loss", "val_loss", "metrics", "train_config")}
save_checkpoint(sys.argv[2], ck.heads, backbone=ck.backbone, image_size=ck.image_size,
                meta=meta, half=True, key_block=ck.key_block)
print("exported", sys.argv[2])
PY
}
export_fp16 "$WORK/fine_tune/best" "$WORK/stage2_fp16"
# stage 3: outlier exposure on crops of the candidates that are not tools
.venv/bin/gaafdex synth negatives --out "$WORK/negatives" --count 500 --seed 11
.venv/bin/gaafdex train --data "$WORK/mix" --out "$WORK/negatives_run" --init "$WORK/stage2_fp16" \
  --epochs 3 --negatives "$WORK/negatives" --concentration all-classes "${RECIPE[@]}"
export_fp16 "$WORK/negatives_run/best" "$WORK/stage3_fp16"
# stage 4: a scripted review's corrections (the tool chosen among the clutter)
rm -rf "$WORK/scenes" "$WORK/review"
.venv/bin/gaafdex synth scenes --out "$WORK/scenes" --seed 6161 --tools screwdriver hammer \
  bottle cup kettle flashlight knife spraybottle mouse lightswitch scissors --repeats 5 \
  --clutter 2 6 --look real --scans "$SCAN"
.venv/bin/gaafdex synth scenes --out "$WORK/scenes" --seed 6262 --tools drill --repeats 80 \
  --clutter 2 6 --look real --scans "$SCAN"
.venv/bin/python -m gaafdex_app.scripted --scenes "$WORK/scenes" --out "$WORK/review" \
  --checkpoint "$OPERATOR" --choose-tool
.venv/bin/gaafdex train --data "$WORK/mix" --out "$WORK/corrections_run" --init "$WORK/stage3_fp16" \
  --epochs 3 --negatives "$WORK/negatives" --corrections "$WORK/review" --correction-weight 4 \
  --concentration all-classes "${RECIPE[@]}"
export_fp16 "$WORK/corrections_run/best" "$WORK/stage4_fp16"
# stage 5 (issue 33's ship rule, docs/real.md): fine-tuned on the real annotations of
# real_adapt as corrections (weight 1, lr 2e-4, 3 epochs, the last kept) beside a small
# cluttered real-look set, as benchmarks/real_loop.py --mode ship measured it
SHARED=${GAAFDEX_SHARED:-../shared}
.venv/bin/gaafdex synth dataset --out "$WORK/weak_8" --per-pair 8 --seed 0 --clutter 2 6 \
  --look real --scans "$SCAN"
rm -rf "$WORK/real_corrections"
# the 59 cases (32 images) annotated when the demo shipped (2026-12-18): not the kettle, the
# HOPE scenes, GQ-CNN's clutter scene 2 and the LM-O desk added since (2026-12-22) nor the
# IIT-AFF images (2026-12-25)
SHIPPED_IDS=$(.venv/bin/python -c "import json; print(' '.join(im['id'] for im in json.load(
  open('data/real/annotations.json'))['images'] if im['id'] not in ('ego_10', 'gqcnn_clutter_2')
  and im['source'] not in ('hope', 'lmo', 'iit')))")
# shellcheck disable=SC2086
.venv/bin/gaafdex real corrections data/real/annotations.json --shared "$SHARED" \
  --out "$WORK/real_corrections" --images $SHIPPED_IDS
.venv/bin/gaafdex train --data "$WORK/weak_8" --out "$WORK/real_run" --init "$WORK/stage4_fp16" \
  --epochs 3 --corrections "$WORK/real_corrections" --correction-weight 1 \
  --holdout-every 0 --val-every 8 --concentration all-classes "${RECIPE[@]}" --lr 2e-4
export_fp16 "$WORK/real_run/epoch_002" checkpoints/demo/gaafdex_demo
.venv/bin/python - <<'PY'
import json
p = "checkpoints/demo/gaafdex_demo.json"
d = json.load(open(p))
d["real_sources"] = ["ego", "gqcnn", "umd", "umd_ood", "ycbv"]
d["real_annotations"] = ("data/real/annotations.json (59 cases, gaafdex real corrections; "
                         "issue 33's ship rule, docs/real.md)")
open(p, "w").write(json.dumps(d, indent=2) + "\n")
PY
# the part memory of every annotation, the 2026-12-22 ones too (ours, off by default:
# docs/real.md)
.venv/bin/gaafdex real memory data/real/annotations.json --shared "$SHARED" \
  --out checkpoints/demo/gaafdex_demo.parts.safetensors
# evaluated on a fresh synthetic test split (another seed than training)
.venv/bin/gaafdex synth dataset --out "$WORK/eval" --per-pair 12 --seed 777 --splits test
.venv/bin/gaafdex evaluate --data "$WORK/eval" --json "$WORK/eval.json" \
  --grid docs/model_eval.jpg | tee docs/model_eval.md
