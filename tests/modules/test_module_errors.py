"""Corrupted inputs raise clear errors."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch

from mixture.errors import InputError
from mixture.modules import make_critic, make_discriminator, make_policy
from mixture.modules.critic import encode_actions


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


def test_is_init_without_its_trailing_dim_is_refused(fc_spec):
    """``is_init`` ``[*B]`` would broadcast against the agent / hidden dims and reset other envs' agents."""
    td = make_batch(fc_spec, (2,), 16, training=False)
    td["is_init"] = torch.tensor([True, False])
    with pytest.raises(InputError, match=r"'is_init' has shape \(2,\), expected \(2, 1\)"):
        make_policy(fc_spec, 16)(td)


@pytest.mark.parametrize("shape", [(2, 2, 1, 8), (2, 2, 16)])  # wrong width; no layer dim
def test_misshapen_hidden_state_is_named(fc_spec, shape):
    td = make_batch(fc_spec, (2,), 16, training=False)
    td["perception", "rhs"] = torch.zeros(shape)
    with pytest.raises(InputError, match=r"\('perception', 'rhs'\) has shape .* expected \(2, 2, 1, 16\)"):
        make_policy(fc_spec, 16)(td)


def test_int32_actions_encode_as_int64_ones(fc_spec):
    td = make_batch(fc_spec, (3,), training=False)
    small = td.clone()
    for g in fc_spec.groups:
        small[g, "action"] = td[g, "action"].to(torch.int32)
    for g in fc_spec.groups:
        got = encode_actions(small, fc_spec, g, what="test")
        expected = torch.nn.functional.one_hot(td[g, "action"], fc_spec.n_actions[g]).float()
        torch.testing.assert_close(got, expected)
    critic, disc = make_critic(fc_spec, shuffle=False), make_discriminator(fc_spec, "decentralized")
    for module, key in ((critic, "state_value"), (disc, "d_logit")):
        a, b = module(td.clone()), module(small)
        for g in fc_spec.groups:
            torch.testing.assert_close(a[g, key], b[g, key])


def test_bfloat16_critic_and_discriminator_run(fc_spec):
    td = make_batch(fc_spec, (3,), training=False)
    for g in fc_spec.groups:
        td[g, "observation"] = td[g, "observation"].to(torch.bfloat16)
    out = make_critic(fc_spec).to(torch.bfloat16)(td.clone())
    assert out["perception", "state_value"].dtype == torch.bfloat16
    out = make_discriminator(fc_spec, "mixed").to(torch.bfloat16)(td.clone())
    assert out["perception", "d_logit"].dtype == torch.bfloat16


def test_observation_of_another_dtype_is_named(fc_spec):
    td = make_batch(fc_spec, (2,), 16, training=False)
    td["action", "observation"] = td["action", "observation"].double()
    for module in (make_policy(fc_spec, 16), make_critic(fc_spec), make_discriminator(fc_spec, "mixed")):
        with pytest.raises(TypeError, match=r"\('action', 'observation'\) is torch.float64 but the module's "
                                            r"parameters are torch.float32"):
            module(td.clone())
