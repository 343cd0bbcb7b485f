#!/usr/bin/env bash
# Mutation testing (mutmut 3, configured in pyproject.toml [tool.mutmut]); not part of CI (slow).
#   bash scripts/mutation.sh                              # the losses: mixture/objectives, ~10 min on one core
#   bash scripts/mutation.sh 'mixture.modules.*'          # the modules (slower)
#   (the trainer's update: scripts/review_mutants.py, the review's named mutants)
# Prints killed / survived for the scope; `.venv/bin/mutmut show NAME` shows a mutant. The score and the
# reason each survivor is equivalent: docs/testing.md.
set -euo pipefail
cd "$(dirname "$0")/.."
SCOPE=${1:-mixture.objectives.*}
bash scripts/setup.sh
.venv/bin/python -m pip install -q -e ".[mutation]"
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1
.venv/bin/mutmut run --max-children "${MUTMUT_CHILDREN:-1}" "$SCOPE" >/dev/null || true
prefix=${SCOPE%\*}
.venv/bin/mutmut results --all true 2>/dev/null | grep -F "$prefix" \
  | awk -F': ' '{n[$2]++} END {for (k in n) print k, n[k]}' | sort
