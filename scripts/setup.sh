#!/usr/bin/env bash
# Create .venv with torch's CPU build first (never a CUDA build), then mixture and its extras.
#
# Which torch wheel: TORCH_INDEX_URL names a wheel index for torch alone. Unset (the default), pip resolves
# torch==2.13.0 itself, which takes the CPU wheel these project machines carry on disk; on a stock Linux
# machine the same request downloads the CUDA build (several GB), so a CPU-only laptop should run
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
# (macOS and Windows wheels on PyPI are CPU builds already). TORCH_VERSION overrides the version.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  if [ -n "${TORCH_INDEX_URL:-}" ]; then
    .venv/bin/python -m pip install -q "torch==${TORCH_VERSION}" --index-url "$TORCH_INDEX_URL"
  else
    .venv/bin/python -m pip install -q "torch==${TORCH_VERSION}"
  fi
fi
# torch is installed first, so the project's lower bound (torch>=2.1) pulls nothing more.
.venv/bin/python -m pip install -q -e ".[dev,plot,ui,ray]"
