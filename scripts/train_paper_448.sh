#!/usr/bin/env bash
# Trains the paper-recipe checkpoint (issue 36): every `gaafdex train` default — the paper's
# 512 → random 448 crops with the aspect kept, LOCATE's optimiser, schedule and MLP, 15
# epochs, batch 16, P() 384 wide with BatchNorm, LOCATE's PartSelect, L_cos on the keys less
# their bias — on the demo's synthetic data (seed 0, 40 per pair), fp32 heads.
#
# It takes longer than a session on a 2-core CPU, so it runs in parts that end on an epoch:
#   scripts/train_paper_448.sh [UNTIL]   # train, or resume, until UNTIL epochs (default 15)
# Each part appends to docs/paper_448.log (the run's per-epoch log lines and the parts' start
# and end), so the log travels with the repository; WORK keeps the data, the feature cache
# (~4 GB) and the run. The schedule is a function of the epoch, so a run made of parts ends
# where an uninterrupted one does. The feature cache is saved in blocks of 64 images as it is
# computed, so a part stopped while caching (killed, or the session's end) resumes there.
#
# DEVICE=cuda trains on a GPU (`gaafdex train --device cuda`); PYTHON=python3 uses that
# interpreter's packages instead of setting up .venv (a machine with no package registry,
# whose torch is its own). Not yet run on a GPU: docs/model.md.
set -euo pipefail
cd "$(dirname "$0")/.."
DEVICE=${DEVICE:-cpu}
if [ -n "${PYTHON:-}" ]; then
  GAAFDEX=("$PYTHON" -m gaafdex_core.cli)
else
  bash scripts/setup.sh
  GAAFDEX=(.venv/bin/gaafdex)
fi
WORK=${WORK:-out/paper_448}
UNTIL=${1:-15}
LOG=docs/paper_448.log
if [ ! -f "$WORK/data/synth.json" ]; then
  "${GAAFDEX[@]}" synth dataset --out "$WORK/data" --per-pair 40 --seed 0 --quiet
fi
RESUME=()
[ -f "$WORK/run/last.json" ] && RESUME=(--resume)
before=$( [ -f "$WORK/run/log.jsonl" ] && wc -l < "$WORK/run/log.jsonl" || echo 0)
echo "# part: until epoch $UNTIL ${RESUME[*]:-(new run)}, started $(date -u +%FT%TZ) on $DEVICE, $(
  lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores" >> "$LOG"
append_log() {  # this part's epochs, then how it ended
  [ -f "$WORK/run/log.jsonl" ] && tail -n +"$((before + 1))" "$WORK/run/log.jsonl" >> "$LOG"
  echo "# part $1 $(date -u +%FT%TZ)" >> "$LOG"
}
trap 'append_log "stopped by a signal (it resumes from its last whole epoch or cache block)"; exit 143' TERM INT
"${GAAFDEX[@]}" train --device "$DEVICE" --data "$WORK/data" --out "$WORK/run" --cache "$WORK/cache" --fp32 \
  --epochs "$UNTIL" --quiet "${RESUME[@]}"
append_log ended
