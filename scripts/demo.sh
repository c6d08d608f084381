#!/usr/bin/env bash
# Sets everything up, then starts the review app on the bundled sample scenes with the demo
# checkpoint: open the printed URL (http://127.0.0.1:8080) in a browser; Ctrl+C stops.
# Records go to ./reviews; extra arguments go to gaafdex-review (see --help).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/gaafdex-review "$@"
