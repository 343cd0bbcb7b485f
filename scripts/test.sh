#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite. Exits non-zero if no test ran.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1
.venv/bin/python -m pytest -q -p no:cacheprovider "$@"
