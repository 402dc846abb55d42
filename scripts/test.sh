#!/usr/bin/env bash
# Set up what is missing, then run the whole test suite (unit tests and real-engine tests).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/python -m pytest -q "$@"
