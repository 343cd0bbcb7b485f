"""Recurrent per-class policy: shapes, message head, primer, step / sequence equivalence."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch, make_spec
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from mixture.errors import InputError
from mixture.modules import make_policy

H = 16


@pytest.mark.parametrize("preset", ["pp-10x10", "pcp-10x10", "fc-20x20"])
@pytest.mark.parametrize("comm", ["attention", "concat", "none"])
def test_step_shapes_heterogeneous_groups(preset, comm):
    spec = make_spec(preset)
    policy = make_policy(spec, H, comm)
    td = make_batch(spec, (5,), H, training=False)
    out = policy(td)
    for g, n in spec.teams.items():
        assert out[g, "action"].shape == (5, n) and out[g, "action"].dtype == torch.int64
        assert out[g, "action"].max() < spec.n_actions[g]
        assert out[g, "action_log_prob"].shape == (5, n)
        assert out[g, "logits"].shape == (5, n, spec.n_actions[g])
        assert out[g, "embedding"].shape == (5, n, H)
        assert out["next", g, "rhs"].shape == (5, n, 1, H)
        assert out["next", g].batch_size == (5, n)


def test_message_head_joint_log_prob():
    spec = make_spec("pcp-5x5", comm_size=26)
    policy = make_policy(spec, H, "none")
    out = policy(make_batch(spec, (7,), H, training=False))
    for g, n in spec.teams.items():
        a, m = out[g, "action"], out[g, "message"]
        assert m.shape == (7, n) and int(m.max()) < 26
        lp_a = torch.log_softmax(out[g, "logits"], -1).gather(-1, a[..., None])[..., 0]
        lp_m = torch.log_softmax(out[g, "message_logits"], -1).gather(-1, m[..., None])[..., 0]
        torch.testing.assert_close(out[g, "action_log_prob"], lp_a + lp_m)


def test_deterministic_mode_takes_argmax(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(make_batch(fc_spec, (6,), H, training=False))
    for g in fc_spec.groups:
        assert torch.equal(out[g, "action"], out[g, "logits"].argmax(-1))


def test_head_weights_are_scaled_down(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    for head in policy.heads.heads.values():
        bound = 1 / head.in_features**0.5  # PyTorch default init: U(-bound, bound)
        assert head.weight.abs().max() <= 0.01 * bound + 1e-9
        assert head.bias.abs().max() > 0.01 * bound  # the bias is not scaled


def test_primer_carries_the_agent_dimension(fc_spec):
    primer = make_policy(fc_spec, H, "concat").make_tensordict_primer()
    for g, n in fc_spec.teams.items():
        assert primer.primers[g, "rhs"].shape == (n, 1, H)
        assert primer.primers[g].shape == (n,)


def _rollout_step_by_step(policy, spec, obs, resets, state0):
    """Feed the policy one step at a time, carrying ("next", g, k) -> (g, k) for every state key k."""
    B, T = resets.shape
    state = dict(state0)  # {(g, k): [B, n, 1, H]}
    steps = []
    for t in range(T):
        td = TensorDict(
            {g: TensorDict({"observation": obs[g][:, t]}, [B, n]) for g, n in spec.teams.items()}, [B]
        )
        for key, v in state.items():
            td.set(key, v)
        td["is_init"] = resets[:, t, None]
        policy(td)
        steps.append(td)
        state = {key: td["next", key[0], key[1]] for key in state}
    return torch.stack(steps, dim=1)  # [B, T]


@pytest.mark.parametrize("comm,comm_memory", [("attention", False), ("concat", False), ("none", False),
                                              ("attention", True), ("concat", True)])
@pytest.mark.parametrize("mid_reset", [False, True])
def test_step_and_sequence_modes_give_the_same_log_probs(comm, comm_memory, mid_reset):
    spec = make_spec("pcp-10x10")
    policy = make_policy(spec, H, comm, shuffle=False, comm_memory=comm_memory)
    B, T = 3, 8
    obs = {g: torch.randn(B, T, n, spec.obs_dims[g]) for g, n in spec.teams.items()}
    resets = torch.zeros(B, T, dtype=torch.bool)
    resets[0, 0] = True  # row 0 starts an episode; rows 1, 2 start mid-episode
    if mid_reset:
        resets[1, 3] = True  # an episode boundary inside a segment
        resets[2, 5] = True
    keys = policy.state_keys
    assert len(keys) == len(spec.groups) * (2 if comm_memory else 1)
    # stored state of the behaviour policy
    state0 = {(g, k): torch.randn(B, spec.teams[g], 1, H) for g, k in keys}
    collected = _rollout_step_by_step(policy, spec, obs, resets, state0)
    # re-run as one [B, T] segment: only the stored state at step 0 and the is_init flags may matter
    seg = collected.select(*[(g, k) for g in spec.groups for k in ("observation", "action")], *keys,
                           "is_init")
    for key in keys:
        seg[key][:, 1:] = 123.0  # later stored states must be ignored in recurrent mode
    with set_recurrent_mode(True):
        evaluated = policy.evaluate(seg.clone())
    lps = policy.log_prob(evaluated)
    for g in spec.groups:
        torch.testing.assert_close(lps[g][0], collected[g, "action_log_prob"], atol=1e-5, rtol=1e-5)
    for key in keys:
        torch.testing.assert_close(evaluated["next", key[0], key[1]], collected["next", key[0], key[1]],
                                   atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("reset", [False, True])
def test_comm_memory_is_a_gru_over_what_was_received(fc_spec, reset):
    """A step with the channel's memory, against the formula written out with ``nn.GRUCell``:
    ``c_t = GRU(ReLU(W e_t + b), c_{t-1})``, ``e_t`` the channel's output, the heads reading ``c_t``."""
    policy = make_policy(fc_spec, H, "attention", comm_memory=True)
    td = make_batch(fc_spec, (5,), H, training=False)
    for g, n in fc_spec.teams.items():
        td[g, "comm_rhs"] = torch.randn(5, n, 1, H)
    td["is_init"] = torch.full((5, 1), reset)
    out = policy(td.clone())
    ref = policy.comm(policy.encoder(td.clone()))  # the channel's output e_t
    for g, n in fc_spec.teams.items():
        net = policy.memory.nets[g]
        cell = torch.nn.GRUCell(H, H)
        cell.load_state_dict({k.replace("_l0", ""): v for k, v in net.gru.state_dict().items()})
        h0 = torch.zeros(5 * n, H) if reset else td[g, "comm_rhs"].reshape(-1, H)
        x = torch.relu(net.encoder(ref[g, "comm_embedding"])).reshape(-1, H)
        c = cell(x, h0).reshape(5, n, H)
        torch.testing.assert_close(out["next", g, "comm_rhs"][..., 0, :], c)
        torch.testing.assert_close(out[g, "logits"], policy.heads.heads[g](c)[..., : fc_spec.n_actions[g]])


def test_comm_memory_needs_a_channel(fc_spec):
    with pytest.raises(InputError, match="comm_memory needs a channel"):
        make_policy(fc_spec, H, "none", comm_memory=True)


def test_comm_memory_primer_and_state_keys(fc_spec):
    policy = make_policy(fc_spec, H, "attention", comm_memory=True)
    primer = policy.make_tensordict_primer()
    keys = {(g, k) for g in fc_spec.groups for k in ("rhs", "comm_rhs")}
    assert set(primer.primers.keys(True, True)) == keys == set(policy.state_keys)
    assert {k for k in policy.in_keys if k != "is_init" and k[1] != "observation"} == keys
    for g, n in fc_spec.teams.items():
        assert primer.primers[g, "comm_rhs"].shape == (n, 1, H)


def test_recurrent_mode_resets_at_is_init(fc_spec):
    """With a reset at step 3, steps 3.. do not depend on the stored state nor on steps 0..2."""
    policy = make_policy(fc_spec, H, "none")
    td = make_batch(fc_spec, (2, 6), H)
    td["is_init"][:, 3] = True
    td2 = td.clone()
    for g in fc_spec.groups:
        td2[g, "rhs"] = torch.randn_like(td2[g, "rhs"])
        td2[g, "observation"][:, :3] += 1.0
    with set_recurrent_mode(True):
        a, b = policy.evaluate(td.clone()), policy.evaluate(td2)
    for g in fc_spec.groups:
        torch.testing.assert_close(a[g, "logits"][:, 3:], b[g, "logits"][:, 3:])
        assert not torch.allclose(a[g, "logits"][:, :3], b[g, "logits"][:, :3])


def test_collector_finds_exactly_one_primer(fc_spec):
    from torchrl.envs import TensorDictPrimer
    from torchrl.modules.utils import get_primers_from_module

    primer = get_primers_from_module(make_policy(fc_spec, H, "attention"))
    # not a Compose of duplicates (docs/torchrl_notes.md#primers-of-wrapped-grus)
    assert isinstance(primer, TensorDictPrimer)
    assert set(primer.primers.keys(True, True)) == {(g, "rhs") for g in fc_spec.groups}
