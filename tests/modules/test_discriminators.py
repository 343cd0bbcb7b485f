"""Discriminators: inputs of each kind, within-class permutation, reward forms."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch, make_spec
from test_critic import _outputs_over_all_orders

from mixture.modules import GAILReward, gail_reward, make_discriminator


@pytest.mark.parametrize("kind", ["decentralized", "centralized", "mixed"])
def test_shapes(kind):
    spec = make_spec("pcp-10x10", comm_size=4)
    d = make_discriminator(spec, kind)
    out = d(make_batch(spec, (5, 2), training=False))
    for g, n in spec.teams.items():
        assert out[g, "d_logit"].shape == (5, 2, n, 1)
    assert sum(p.numel() for p in d.parameters()) > 0


def _changed(td, g, agent, what):
    out = td.clone()
    if what == "observation":
        out[g, "observation"][..., agent, :] += 1.0
    else:
        out[g, "action"][..., agent] = (out[g, "action"][..., agent] + 1) % 5
    return out


def _diff(d, a, b, g):
    return (d(a.clone())[g, "d_logit"] - d(b.clone())[g, "d_logit"]).abs()[..., 0]  # [*B, n]


def test_what_each_kind_reads():
    spec = make_spec("fc-10x10")
    td = make_batch(spec, (4,), training=False)
    dec = make_discriminator(spec, "decentralized")
    cen = make_discriminator(spec, "centralized")
    mix = make_discriminator(spec, "mixed", shuffle=False)
    obs1 = _changed(td, "perception", 1, "observation")
    act1 = _changed(td, "perception", 1, "action")
    # decentralized: D_i reads only (o_i, a_i)
    d = _diff(dec, td, obs1, "perception")
    assert d[:, 1].min() > 0 and d[:, [0, 2]].max() == 0
    assert _diff(dec, td, obs1, "action").max() == 0
    # centralized: one D shared by every agent, reading everything
    out = cen(obs1.clone())
    z = torch.cat([out[g, "d_logit"] for g in spec.groups], -2)
    assert torch.equal(z, z[..., :1, :].expand_as(z))
    assert _diff(cen, td, act1, "action").min() > 0
    # mixed: every D_i reads all observations but only its own action
    assert _diff(mix, td, obs1, "action").min() > 0
    d = _diff(mix, td, act1, "perception")
    assert d[:, 1].min() > 0 and d[:, [0, 2]].max() == 0
    assert _diff(mix, td, act1, "action").max() == 0


def test_mixed_discriminator_within_class_permutation():
    spec = make_spec("fc-10x10")
    mix = make_discriminator(spec, "mixed")
    td = make_batch(spec, (2,), training=False)
    perm = torch.tensor([2, 0, 1])
    permuted = td.clone()
    permuted["action"] = td["action"][:, perm]
    for g in spec.groups:
        a = _outputs_over_all_orders(mix, [mix.gather[g]], td, g, "d_logit")
        b = _outputs_over_all_orders(mix, [mix.gather[g]], permuted, g, "d_logit")
        if g == "action":
            a = a[..., perm]
        torch.testing.assert_close(a.sort(0).values, b.sort(0).values, atol=1e-6, rtol=1e-5)
    # control: a fixed order is not invariant
    fixed = make_discriminator(spec, "mixed", shuffle=False)
    assert (
        fixed(td.clone())["perception", "d_logit"] - fixed(permuted)["perception", "d_logit"]
    ).abs().max() > 0


def test_mixed_shares_one_permutation_per_call():
    spec = make_spec("fc-10x10")
    mix = make_discriminator(spec, "mixed")
    idx = mix.gather["perception"].index()
    assert all(torch.equal(v, v[:1].expand_as(v)) for v in idx.values())


def test_reward_forms_by_hand():
    z = torch.tensor([0.0, math.log(3.0), -50.0])  # D = 1/2, 3/4, ~0
    torch.testing.assert_close(
        gail_reward(z, "log_d", 1e-8),
        torch.tensor([math.log(0.5 + 1e-8), math.log(0.75 + 1e-8), math.log(1e-8)]),
    )
    torch.testing.assert_close(
        gail_reward(z, "neg_log_1m_d", 1e-8),
        torch.tensor([-math.log(0.5 + 1e-8), -math.log(0.25 + 1e-8), 0.0]),
        atol=1e-6,
        rtol=0,
    )
    torch.testing.assert_close(gail_reward(z, "logit"), z)
    with pytest.raises(ValueError, match="unknown reward form"):
        gail_reward(z, "nope")


def test_gail_reward_module_writes_next_reward_without_grad():
    spec = make_spec("fc-5x5")
    d = make_discriminator(spec, "mixed")
    td = make_batch(spec, (3, 4), training=False, reward=False)
    GAILReward(d)(td)
    for g, n in spec.teams.items():
        r = td["next", g, "reward"]
        assert r.shape == (3, 4, n, 1) and not r.requires_grad and (r <= 0).all()
