#!/usr/bin/env bash
# Sets everything up, then runs the main job on a bundled sample scene: a grasp proposal from
# its ground-truth heatmap, written as JSON and drawn over the image in out/demo_proposal.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/gaafdex gestures
.venv/bin/gaafdex propose sample_scenes/drill_press_hold --task press \
  --heatmap sample_scenes/drill_press_hold/gt_press.png \
  --out out/demo_proposal.json --render out/demo_proposal.png
echo "wrote out/demo_proposal.json and out/demo_proposal.png"
