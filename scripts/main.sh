#!/usr/bin/env bash
# The main job: set up what is missing, then run the quick campaign (the paper's 7 x 5 matrix on
# reduced specimens) with its fits and report, on an embedded Dask cluster. Rerunning resumes:
# finished runs are kept and skipped. Extra arguments go to `rfca campaign`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/rfca campaign "${CAMPAIGN:-campaigns/quick.toml}" --out "${OUT:-runs/quick}" "$@"
