#!/usr/bin/env bash
# The documentation site: `scripts/docs.sh` builds it into site/ with `mkdocs build --strict` (a
# broken link or any warning fails); `scripts/docs.sh serve` serves it at http://127.0.0.1:8000
# with live reload. Sets up what is missing first (scripts/setup.sh installs mkdocs).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
if [ "${1:-build}" = "serve" ]; then
  shift
  exec .venv/bin/mkdocs serve --strict "$@"
fi
exec .venv/bin/mkdocs build --strict "$@"
