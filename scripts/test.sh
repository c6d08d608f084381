#!/usr/bin/env bash
# Sets everything up (with Debian's chromium for the browser tests), then runs the linter,
# the type checker and the whole test suite (extra arguments go to pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --browser
if [ -z "${GAAFDEX_SHARED:-}" ] && [ -d ../shared/reference ]; then
  export GAAFDEX_SHARED=../shared
fi
.venv/bin/ruff check .
.venv/bin/mypy
exec .venv/bin/python -m pytest "$@"
