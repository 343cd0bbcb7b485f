"""Shared fixtures of the module tests (helpers live in ``batches.py``)."""

from __future__ import annotations

import pytest
import torch
from batches import make_spec

from mixture.modules import AgentGroups


@pytest.fixture
def fc_spec() -> AgentGroups:
    return make_spec("fc-5x5")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
