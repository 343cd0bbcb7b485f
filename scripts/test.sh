#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite. Exits non-zero if no test ran.
# Tests run in MIXTURE_TEST_WORKERS processes (pytest-xdist; default 2, this project's core count; 0 runs
# them in this one process), one torch thread each. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1
.venv/bin/python -m pytest -q -p no:cacheprovider -n "${MIXTURE_TEST_WORKERS:-2}" "$@"
