#!/usr/bin/env bash
# Set up what is missing (also headless Chromium, which the report and documentation tests drive;
# the documentation tests drive it through playwright, installed by setup.sh), then run the
# whole test suite: unit tests, and real-engine tests on tiny specimens.
#
#   scripts/test.sh            everything (README gives its time)
#   scripts/test.sh --unit     the fast tier: tests/unit only, no engine starts
#
# Other arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
if ! command -v chromium >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
paths=()
if [ "${1:-}" = "--unit" ]; then
  shift
  paths=(tests/unit)
fi
# one pytest worker per core, a test file's engine tests on one worker (tests/conftest.py groups
# them); the slowest tests are listed at the end
exec .venv/bin/python -m pytest -q -n auto --dist loadgroup --durations=25 "$@" "${paths[@]}"
