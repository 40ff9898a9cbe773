#!/usr/bin/env bash
# The README's first command: set up .venv, then run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/maglev sim table3 "$@"
