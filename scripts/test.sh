#!/usr/bin/env bash
# The README's test command: set up .venv, run the linter, then the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# the report's browser test renders report.html in headless Chromium from Debian's packages: install it where it
# is missing and we may (root with apt-get, as CI runs); elsewhere that test is skipped and says why
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "maglev: installing chromium (apt-get) for the report's browser test" >&2
    mkdir -p .venv
    if ! (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
        >.venv/chromium-install.log 2>&1; then
      echo "maglev: warning: apt-get install chromium failed; the last lines of .venv/chromium-install.log:" >&2
      tail -n 20 .venv/chromium-install.log >&2
    fi
  else
    echo "maglev: warning: chromium is missing and cannot be installed here (needs root and apt-get)" >&2
  fi
fi
.venv/bin/ruff check .
# two workers, a test file each at a time (its module fixtures computed once): every graph test has its own domain
# id (tests/graph_harness.py) and free ports, so two run side by side as on a busy machine
exec .venv/bin/python -m pytest -q -p no:cacheprovider -n 2 --dist loadfile --durations=50 "$@" tests
