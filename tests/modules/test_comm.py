"""Communication: attention makes agents influence each other; 'none' does not."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch, make_spec

from mixture.modules import make_policy

H = 16


def _action_logits(policy, td):
    return policy(td.clone())["action", "logits"]


@pytest.mark.parametrize("comm", ["attention", "concat"])
def test_perception_observation_changes_action_agent_logits(fc_spec, comm):
    policy = make_policy(fc_spec, H, comm, shuffle=False)
    td = make_batch(fc_spec, (4,), H, training=False)
    base = _action_logits(policy, td)
    changed = td.clone()
    changed["perception", "observation"][:, 0] += 3.0
    other = _action_logits(policy, changed)
    assert (base - other).abs().max() > 1e-6


def test_without_comm_the_action_agent_ignores_perception(fc_spec):
    policy = make_policy(fc_spec, H, "none")
    td = make_batch(fc_spec, (4,), H, training=False)
    changed = td.clone()
    changed["perception", "observation"] += 3.0
    torch.testing.assert_close(_action_logits(policy, td), _action_logits(policy, changed))


def test_attention_is_permutation_equivariant_within_a_class():
    spec = make_spec("fc-10x10")
    policy = make_policy(spec, H, "attention")
    td = make_batch(spec, (3,), H, training=False)
    perm = torch.tensor([2, 0, 1])
    permuted = td.clone()
    permuted["perception"] = td["perception"][:, perm]
    a, b = policy(td.clone()), policy(permuted)
    torch.testing.assert_close(
        b["perception", "logits"], a["perception", "logits"][:, perm], atol=1e-6, rtol=1e-5
    )
    torch.testing.assert_close(b["action", "logits"], a["action", "logits"], atol=1e-6, rtol=1e-5)


def test_concat_channel_gradient_reaches_other_agents_encoder(fc_spec):
    policy = make_policy(fc_spec, H, "concat")
    out = policy(make_batch(fc_spec, (4,), H, training=False))
    out["action", "logits"].sum().backward()
    assert policy.encoder.nets["perception"].encoder.weight.grad.abs().sum() > 0
