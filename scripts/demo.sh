#!/usr/bin/env bash
# Sets everything up, then runs the main job on a bundled sample scene: the demo checkpoint
# predicts the drill's press heatmap and gesture, post-processing turns them into a grasp,
# written as JSON and drawn over the image in out/demo_prediction.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/gaafdex gestures
.venv/bin/gaafdex predict sample_scenes/drill_press_hold --task press \
  --out out/demo_prediction.json --render out/demo_prediction.png
echo "wrote out/demo_prediction.json and out/demo_prediction.png"
