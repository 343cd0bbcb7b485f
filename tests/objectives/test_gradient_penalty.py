"""The discriminator's gradient penalty against a hand-computed case, for every discriminator kind.

With every ReLU held in its linear region (large positive first-layer bias, identity second layer), each
net is affine, ``D(x) = w3 . (W1 x + b1) + b3``, so ``grad_x D = W1^T w3`` is the same for every input and
the penalty is ``mean over (sample, agent) rows of (||W1^T w3|| - 1)^2`` — no autograd needed.
"""

from __future__ import annotations

import pytest
import torch
from batches import make_batch

from mixture.modules import make_discriminator
from mixture.objectives import DiscriminatorLoss


def _affine(net: torch.nn.Sequential) -> torch.Tensor:
    """Force the MLP into its linear region; returns the input gradient ``W1^T w3`` ``[in]``."""
    first, second, last = net[0], net[2], net[4]
    with torch.no_grad():
        first.bias.fill_(100.0)  # |W1 x| is a few units for these inputs: every unit stays active
        second.weight.copy_(torch.eye(second.weight.shape[0]))
        second.bias.zero_()
    return (first.weight.T @ last.weight.T).squeeze(-1).detach()


@pytest.mark.parametrize("kind", ["decentralized", "centralized", "mixed"])
def test_gradient_penalty_by_hand(fc_spec, kind):
    d = make_discriminator(fc_spec, kind, shuffle=False)
    grads = {name: _affine(net) for name, net in d.nets.items()}
    if kind == "centralized":  # one row per sample
        rows = {"_joint": 1}
    else:  # one row per (sample, agent) of each class
        rows = dict(fc_spec.teams)
    norms = {k: grads[k].norm().item() for k in rows}
    expected = sum(r * (norms[k] - 1) ** 2 for k, r in rows.items()) / sum(rows.values())
    squared = sum(r * norms[k] ** 2 for k, r in rows.items()) / sum(rows.values())
    assert abs(expected - squared) > 0.1  # the case tells (||g|| - 1)^2 from ||g||^2
    loss = DiscriminatorLoss(d, gp_coef=10.0)
    out = loss(make_batch(fc_spec, (6,), training=False), make_batch(fc_spec, (6,), training=False, seed=5))
    assert out["loss_gradient_penalty"].item() == pytest.approx(10.0 * expected, rel=1e-4)
    out["loss_gradient_penalty"].backward()  # differentiable: it reaches the first-layer weights
    assert all(net[0].weight.grad.abs().sum() > 0 for net in d.nets.values())


@pytest.mark.parametrize("kind", ["decentralized", "centralized", "mixed"])
def test_gradient_penalty_leaves_padded_steps_out(fc_spec, kind):
    """Padded steps (mask False) hold garbage: the penalty of a masked [2, 4] batch is the penalty of its
    5 valid steps alone, whatever the padding holds (an MLP's input gradient depends on the input)."""
    mask = torch.tensor([[True, True, True, False], [True, True, False, False]])
    torch.manual_seed(0)
    loss = DiscriminatorLoss(make_discriminator(fc_spec, kind, shuffle=False), gp_coef=1.0)
    pol = make_batch(fc_spec, (2, 4), training=False, seed=1)
    exp = make_batch(fc_spec, (2, 4), training=False, seed=2)
    torch.manual_seed(3)
    alone = loss(pol[mask], exp[mask])["loss_gradient_penalty"]  # [5] rows, no mask
    pol["collector", "mask"] = mask
    exp["collector", "mask"] = mask
    values = []
    for garbage in (40.0, -25.0):
        for g in fc_spec.groups:
            pol[g, "observation"][~mask] = garbage
            exp[g, "observation"][~mask] = -garbage
        torch.manual_seed(3)  # the same interpolation weights
        values.append(loss(pol, exp)["loss_gradient_penalty"])
    assert values[0].item() == pytest.approx(alone.item(), rel=1e-5)
    assert values[1].item() == pytest.approx(alone.item(), rel=1e-5)
