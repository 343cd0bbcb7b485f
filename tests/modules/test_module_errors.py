"""Corrupted inputs raise clear errors."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch

from mixture.modules import make_critic, make_discriminator, make_policy


def test_nan_observation(fc_spec):
    td = make_batch(fc_spec, (2,), training=False)
    td["perception", "observation"][0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"'perception', 'observation'.*NaN"):
        make_policy(fc_spec, 16)(td)


def test_wrong_observation_shape(fc_spec):
    td = make_batch(fc_spec, (2,), training=False)
    td["action", "observation"] = torch.zeros(2, 1, 7)
    with pytest.raises(ValueError, match=r"shape \(2, 1, 7\), expected \[\*B, 1, 2\]"):
        make_policy(fc_spec, 16)(td)


def test_missing_key(fc_spec):
    td = make_batch(fc_spec, (2,), training=False)
    del td["action", "action"]
    with pytest.raises(KeyError, match=r"missing key \('action', 'action'\)"):
        make_critic(fc_spec)(td)


def test_action_out_of_range(fc_spec):
    td = make_batch(fc_spec, (2,), training=False)
    td["perception", "action"][0, 0] = 9
    with pytest.raises(ValueError, match="outside"):
        make_discriminator(fc_spec, "mixed")(td)


def test_float_actions_rejected(fc_spec):
    td = make_batch(fc_spec, (2,), training=False)
    td["perception", "action"] = td["perception", "action"].float()
    with pytest.raises(TypeError, match="integer"):
        make_critic(fc_spec)(td)


def test_unknown_names(fc_spec):
    with pytest.raises(ValueError, match="unknown comm"):
        make_policy(fc_spec, 16, "radio")
    with pytest.raises(ValueError, match="unknown discriminator kind"):
        make_discriminator(fc_spec, "global")
    with pytest.raises(ValueError, match="divisible"):
        make_policy(fc_spec, 15, "attention")
