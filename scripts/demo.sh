#!/usr/bin/env bash
# The README's first command: set up .venv, then run the main job: the paper's experiments (Table 3 and a live
# switching run) through the ROS 2 node graph in lockstep, recorded to bags, analysed into Table 3, the figures
# of Section 4 and a report (runs/suite_<time>/report.html). Extra arguments go to `maglev experiment suite`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/maglev experiment suite "$@"
