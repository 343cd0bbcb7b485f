"""Fixtures of the loss tests; the batch helpers are shared with tests/modules (``batches.py``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "modules"))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def fc_spec():
    from batches import make_spec

    return make_spec("fc-5x5")
