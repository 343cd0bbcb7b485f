"""The K-means communication heuristic (docs/original.md#k-means-messages) and the message layout of
the env's comm option."""

from __future__ import annotations

import pytest
import torch

from mixture.data import generate_demos, load_demos, save_demos
from mixture.data.kmeans_comm import (
    add_comm,
    frame_stack,
    kmeans,
    kmeans_messages,
    message_observation,
    receiver_senders,
)
from mixture.envs import list_presets, make, resolve
from mixture.errors import InputError


def test_kmeans_recovers_separated_blobs():
    gen = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    truth = torch.arange(4).repeat_interleave(50)
    x = centres[truth] + 0.1 * torch.randn(200, 2, generator=gen)
    c, labels, inertia = kmeans(x, 4, seed=0)
    # every true blob maps to exactly one cluster and vice versa
    pairs = set(zip(truth.tolist(), labels.tolist()))
    assert len(pairs) == 4 and len({b for _, b in pairs}) == 4
    assert inertia < 200 * 3 * 0.01 * 2
    assert torch.allclose(c[labels[::50]].float(), centres, atol=0.1)


def test_kmeans_same_seed_same_labels():
    x = torch.randn(1500, 8, generator=torch.Generator().manual_seed(1))
    a = kmeans(x, 26, seed=7)
    b = kmeans(x, 26, seed=7)
    assert torch.equal(a[1], b[1]) and torch.equal(a[0], b[0])
    c = kmeans(x, 26, seed=8)
    assert not torch.equal(a[1], c[1])  # the seed matters (different k-means++ start)


def test_kmeans_fewer_distinct_points_than_clusters():
    x = torch.tensor([[0.0], [1.0], [1.0], [0.0], [2.0]])
    _, labels, inertia = kmeans(x, 26, seed=0)
    assert inertia == 0.0 and labels.shape == (5,)
    assert labels[0] == labels[3] and labels[1] == labels[2] and len(set(labels.tolist())) == 3


def test_frame_stack_zeros_at_episode_start():
    obs = torch.arange(1, 7, dtype=torch.float32).reshape(6, 1, 1)
    is_init = torch.tensor([True, False, False, True, False, False]).unsqueeze(-1)
    st = frame_stack(obs, is_init)
    assert st.squeeze(1).tolist() == [[1, 0], [2, 1], [3, 2], [4, 0], [5, 4], [6, 5]]


def test_kmeans_messages_deterministic(pp_demos):
    a = kmeans_messages(pp_demos, resolve("pp-5x5"), 26, seed=0)
    b = kmeans_messages(pp_demos, resolve("pp-5x5"), 26, seed=0)
    assert torch.equal(a["predator"], b["predator"])
    m = a["predator"]
    assert m.shape == pp_demos["predator", "action"].shape and m.dtype == torch.int64
    assert 0 <= int(m.min()) and int(m.max()) < 26
    # labels are the nearest centres of the 2-frame stacks: equal stacks get equal messages
    st = frame_stack(pp_demos["predator", "observation"], pp_demos["is_init"]).reshape(-1, 10)
    flat = m.reshape(-1)
    _, inv = torch.unique(st, dim=0, return_inverse=True)
    for u in inv.unique()[:50]:
        assert flat[inv == u].unique().numel() == 1


def test_generated_comm_set_is_seeded(pcp_comm_demos):
    again = generate_demos("pcp-5x5", 300, seed=0, comm_size=26, num_envs=16)
    for g in ("predator", "capture"):
        assert torch.equal(again[g, "message"], pcp_comm_demos[g, "message"])
        assert torch.equal(again[g, "observation"], pcp_comm_demos[g, "observation"])
    cfg = resolve("pcp-5x5", comm_size=26)
    for g in cfg.groups:
        assert pcp_comm_demos[g, "observation"].shape[-1] == cfg.obs_dim(g)


def test_sender_order_matches_docs():
    """fc-5x5: action0 hears perception0, perception1; perception1 hears action0 then perception0."""
    s = receiver_senders(resolve("fc-5x5"))  # global order: perception0, perception1, action0
    assert s["action"].tolist() == [[0, 1]]
    assert s["perception"].tolist() == [[2, 1], [2, 0]]


@pytest.mark.parametrize("null", [False, True])
@pytest.mark.parametrize("preset", list_presets())
def test_message_layout_equals_env_comm_observation(preset, null, rollout_with_messages):
    """add_comm writes the incoming messages exactly as the env's comm option does, for the same messages."""
    env = make(preset, num_envs=3, seed=0, comm_size=26, null_message=null, max_steps=10)
    cfg = env.config
    steps = 25  # every row holds resets (time limit 10), so episode starts inside rows are covered
    r, sent = rollout_with_messages(env, steps, seed=1)
    flat = r.reshape(-1)  # rows start with a reset, so rows concatenate into whole-episode order
    flat.set("is_init", (flat["episode_len"] == 0))
    base = flat.clone()
    base_cfg = resolve(preset, max_steps=10)
    assert int(flat["is_init"].sum()) >= 3 * 3
    for g in cfg.groups:  # the plain env observation, as in a comm-less demo set
        base.set((g, "observation"), flat[g, "observation"][..., -base_cfg.env_obs_dim(g):])
        base.set(("next", g, "observation"), flat["next", g, "observation"][..., -base_cfg.env_obs_dim(g):])
        base.del_((g, "message"))
    msgs = {g: sent[g].reshape(-1, cfg.teams[g]) for g in cfg.groups}
    out = add_comm(base, base_cfg, 26, null_message=null, messages=msgs)
    for g in cfg.groups:
        assert torch.equal(out[g, "message"], msgs[g])
        assert torch.equal(out[g, "observation"], flat[g, "observation"]), g
        assert torch.equal(out["next", g, "observation"], flat["next", g, "observation"]), g


def test_message_observation_null_is_zero():
    cfg = resolve("pp-5x5", comm_size=4, null_message=True)
    obs = message_observation({"predator": torch.tensor([[3, 1, 0]])}, cfg, 4, null_message=True)["predator"]
    assert obs.shape == (1, 3, 2 * 3)
    # receiver 0 hears predator1 (1) then predator2 (0); receiver 1 hears 0 (null -> zeros) then 2
    assert obs[0, 0].tolist() == [0, 1, 0, 1, 0, 0]
    assert obs[0, 1].tolist() == [0, 0, 0, 1, 0, 0]


def test_comm_set_loads_on_comm_env(tmp_path, pcp_comm_demos):
    path = save_demos(pcp_comm_demos, tmp_path / "c")
    env = make("pcp-5x5", num_envs=2, comm_size=26)
    td = load_demos(path, env)
    for g in ("predator", "capture"):
        assert td[g, "observation"].shape[-1] == env.observation_spec[g, "observation"].shape[-1]


@pytest.mark.parametrize("other", [dict(preset="pp-5x5", vision=1), dict(preset="pp-5x5", n_predator=4),
                                   dict(preset="pcp-5x5")])
def test_add_comm_refuses_a_config_the_demos_were_not_recorded_for(pp_demos, other):
    """pp-5x5's predator observation is [pos(2), vision(0)] = 5 wide (3 channels x 1 cell); a config that
    reads another width or team size would cut the wrong features (or keep them all) without a word."""
    preset = other.pop("preset")
    cfg = resolve(preset, **other)
    with pytest.raises(InputError, match=r"\('predator', 'observation'\) has shape \(\d+, 3, 5\).*another "
                                         r"preset"):
        add_comm(pp_demos, cfg, 4)
    with pytest.raises(InputError, match="another preset"):
        kmeans_messages(pp_demos, cfg, 4)


def test_add_comm_accepts_a_set_with_comm_already(pcp_comm_demos):
    cfg = resolve("pcp-5x5")
    again = add_comm(pcp_comm_demos, cfg, 26, messages={g: pcp_comm_demos[g, "message"] for g in cfg.groups})
    for g in cfg.groups:
        torch.testing.assert_close(again[g, "observation"], pcp_comm_demos[g, "observation"])
