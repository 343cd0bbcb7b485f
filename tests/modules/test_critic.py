"""Centralised critic: shapes, what it reads, invariance to within-class order."""

from __future__ import annotations

import torch
from batches import make_batch, make_spec

from mixture.modules import make_critic


def test_shapes_and_own_action_is_ignored():
    spec = make_spec("pcp-10x10")
    critic = make_critic(spec, 32, shuffle=False)
    td = make_batch(spec, (4, 3), training=False)
    v = critic(td.clone())
    for g, n in spec.teams.items():
        assert v[g, "state_value"].shape == (4, 3, n, 1)
    changed = td.clone()
    changed["capture", "action"][..., 0] = (changed["capture", "action"][..., 0] + 1) % 6
    w = critic(changed)
    # capture agent 0's own value ignores its own action, everybody else's value sees it
    torch.testing.assert_close(w["capture", "state_value"][..., 0, :], v["capture", "state_value"][..., 0, :])
    assert (w["capture", "state_value"][..., 1:, :] - v["capture", "state_value"][..., 1:, :]).abs().max() > 0
    assert (w["predator", "state_value"] - v["predator", "state_value"]).abs().max() > 0


def _outputs_over_all_orders(module, gathers, td, g, key):
    """Every output the randomly-ordered module can give: [n_orders, *B, n_g]."""
    outs = []
    for combo in _product(*[list(x.all_indices()) for x in gathers]):
        for gather, idx in zip(gathers, combo):
            gather.fixed_index = idx
        outs.append(module(td.clone())[g, key][..., 0])
    for gather in gathers:
        gather.fixed_index = None
    return torch.stack(outs)


def _product(*lists):
    import itertools

    return list(itertools.product(*lists))


def test_within_class_permutation_leaves_the_critic_unchanged():
    """Permuting the perception agents permutes their values and leaves the action agents' values: as
    multisets over every within-class order the module may draw (the shuffle makes it order-blind)."""
    spec = make_spec("fc-10x10")
    critic = make_critic(spec, 16)
    td = make_batch(spec, (2,), training=False)
    perm = torch.tensor([1, 2, 0])
    permuted = td.clone()
    permuted["perception"] = td["perception"][:, perm]
    for g in spec.groups:
        a = _outputs_over_all_orders(critic, [critic.gather[g]], td, g, "state_value")
        b = _outputs_over_all_orders(critic, [critic.gather[g]], permuted, g, "state_value")
        if g == "perception":
            a = a[..., perm]
        torch.testing.assert_close(a.sort(0).values, b.sort(0).values, atol=1e-6, rtol=1e-5)


def test_fixed_order_critic_is_not_invariant():
    """Control: without the shuffle, the critic does depend on teammate order (so the test above can fail)."""
    spec = make_spec("fc-10x10")
    critic = make_critic(spec, 16, shuffle=False)
    td = make_batch(spec, (2,), training=False)
    permuted = td.clone()
    permuted["perception"] = td["perception"][:, torch.tensor([1, 2, 0])]
    a, b = critic(td.clone())["action", "state_value"], critic(permuted)["action", "state_value"]
    assert (a - b).abs().max() > 1e-6
