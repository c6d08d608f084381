#!/usr/bin/env bash
# Sets everything up, then runs the main job on the bundled sample scene: a grasp proposal
# from its heatmap, printed as JSON and drawn over the image in out/demo_proposal.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/gaafdex gestures
.venv/bin/gaafdex propose sample_scenes/cup_table --task hold \
  --heatmap sample_scenes/cup_table/heatmap_hold.png \
  --out out/demo_proposal.json --render out/demo_proposal.png
echo "wrote out/demo_proposal.json and out/demo_proposal.png"
