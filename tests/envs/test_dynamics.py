"""Scripted scenarios for the dynamics of docs/original.md#environments (each sets a hand-made state
on env 0)."""

import pytest
import torch
from envtools import act, place, set_targets

from mixture.envs import make

UP, RIGHT, DOWN, LEFT, STAY, SPECIAL = range(6)


def test_predator_freezes_on_prey():
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(2, 2), (0, 0), (4, 4)]})
    set_targets(env, [(2, 2)])
    td = act(env, td, {"predator": [RIGHT, RIGHT, LEFT]})
    assert (env.x[0].tolist(), env.y[0].tolist()) == ([2, 1, 3], [2, 0, 4])
    assert td["predator", "reward"][0, :, 0].tolist() == pytest.approx([0.0, -0.05, -0.05])


def test_moves_off_the_grid_stay():
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(0, 0), (4, 4), (0, 4)]})
    set_targets(env, [(2, 2)])
    act(env, td, {"predator": [UP, RIGHT, LEFT]})
    assert env.x[0].tolist() == [0, 4, 0] and env.y[0].tolist() == [0, 4, 4]


def test_agents_never_collide():
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(1, 2), (3, 2), (2, 1)]})
    set_targets(env, [(4, 4)])
    act(env, td, {"predator": [RIGHT, LEFT, DOWN]})
    assert env.x[0].tolist() == [2, 2, 2] and env.y[0].tolist() == [2, 2, 2]
    assert env.global_state()[0, 0, 2, 2] == 3  # counts per class


def test_pp_success_and_time_limit():
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(2, 2), (2, 2), (1, 2)]})
    set_targets(env, [(2, 2)])
    td = act(env, td, {"predator": [STAY, STAY, RIGHT]})
    assert td["terminated"].item() and td["won"].item() and not td["truncated"].item()
    assert td["predator", "terminated"].all()
    env = make("pp-5x5", seed=0, max_steps=3)
    td = env.reset()
    place(env, {"predator": [(0, 0), (0, 1), (0, 2)]})
    set_targets(env, [(4, 4)])
    for t in range(3):
        td = act(env, td, {"predator": [STAY] * 3})
        assert td["truncated"].item() == (t == 2) and not td["terminated"].item()
    assert td["done"].item() and td["episode_len"].item() == 3 and not td["won"].item()


def test_capture_agent_must_stand_on_prey_before_capturing_and_never_leaves():
    env = make("pcp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(0, 0), (4, 4)], "capture": [(1, 2)]})
    set_targets(env, [(2, 2)])
    td = act(env, td, {"capture": [SPECIAL]})  # next to the prey: no capture
    assert not env.captured[0, 0]
    td = act(env, td, {"capture": [RIGHT]})  # moves onto the prey
    assert (env.x[0, 2].item(), env.y[0, 2].item()) == (2, 2) and not env.captured[0, 0]
    td = act(env, td, {"capture": [LEFT]})  # on the prey: cannot leave
    assert (env.x[0, 2].item(), env.y[0, 2].item()) == (2, 2)
    assert td["capture", "reward"][0, 0, 0].item() == pytest.approx(-0.05)
    td = act(env, td, {"capture": [SPECIAL]})
    assert env.captured[0, 0] and td["num_captured"].item() == 1
    assert td["capture", "reward"][0, 0, 0].item() == 0.0
    assert not td["terminated"].item()  # predators are not on the prey yet
    place(env, {"predator": [(2, 1), (2, 3)]})
    td = act(env, td, {"predator": [DOWN, UP], "capture": [UP]})
    assert td["terminated"].item() and td["won"].item()
    assert (env.x[0, 2].item(), env.y[0, 2].item()) == (2, 2)


def _quiet_fire(env, fires):
    """One front per fire cell and no drift (spread rate ~0)."""
    set_targets(env, fires)
    F = env.fx.shape[1]
    env.alive[0] = False
    for k, (x, y) in enumerate(fires[:F]):
        env.fx[0, k], env.fy[0, k], env.alive[0, k] = float(x), float(y), True
    env.spread_rate[0] = 1e-15


def test_extinguish_removes_cell_and_front():
    env = make("fc-5x5", seed=0)
    td = env.reset()
    place(env, {"perception": [(0, 0), (4, 4)], "action": [(3, 1)]})
    _quiet_fire(env, [(3, 1)])
    td = act(env, td, {"action": [SPECIAL]})
    assert not env.target[0].any() and not env.alive[0].any()
    assert td["terminated"].item() and td["won"].item() and td["num_extinguished"].item() == 1
    assert td["action", "reward"][0, 0, 0].item() == pytest.approx(-0.1 + 10.0)
    assert td["perception", "reward"][0, :, 0].tolist() == pytest.approx([-0.1 + 10.0] * 2)


def test_extinguish_off_fire_is_a_noop():
    env = make("fc-10x10", seed=0)
    td = env.reset()
    place(env, {"perception": [(0, 0)] * 3, "action": [(5, 5), (6, 6), (6, 6)]})
    _quiet_fire(env, [(6, 6)])
    td = act(env, td, {"action": [SPECIAL, SPECIAL, SPECIAL]})
    assert not env.target[0].any() and td["num_extinguished"].item() == 1  # one cell, doused once
    rewards = td["action", "reward"][0, :, 0].tolist()
    assert rewards == pytest.approx([-0.1, -0.1 + 10.0, -0.1])


def test_fire_front_ignites_the_cell_it_drifts_into():
    env = make("fc-10x10", seed=0)
    env.reset()
    env.fx[:, 0], env.fy[:, 0] = 4.5, 4.5
    env.alive[:, 0] = True
    env.spread_rate[:] = 6.9
    env.wind_speed[:] = 4.0
    env.wind_dir[:] = 0.0  # drift along +y
    before = env.target.clone()
    env._propagate(None)
    assert torch.allclose(env.fx[:, 0], torch.tensor(4.5))
    assert (env.fy[:, 0] > 4.5 + 1.0).all()  # C = 0.5 R (1 - 1/HB) ~ 0.48 * 6.9 / ... > 1
    cells = env.fy[:, 0].long() * 10 + 4
    assert env.target.gather(1, cells[:, None]).all()
    assert (env.target | ~before).all()  # burning cells never burn out


def test_vision_crops_and_boundary_channel():
    env = make("fc-10x10", seed=0)
    td = env.reset()
    place(env, {"perception": [(0, 0), (1, 1), (9, 5)], "action": [(1, 0), (5, 5), (5, 5)]})
    _quiet_fire(env, [(0, 1)])
    td = act(env, td, {})
    obs = td["perception", "observation"][0]
    assert obs[0, :2].tolist() == [-1.0, -1.0]
    v = obs[0, 2:].view(4, 3, 3)  # channels: perception, action, fire, boundary; rows y-1..y+1
    assert v[0].tolist() == [[0, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert v[1].tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert v[2].tolist() == [[0, 0, 0], [0, 0, 0], [0, 1, 0]]
    assert v[3].tolist() == [[1, 1, 1], [1, 0, 0], [1, 0, 0]]
    v2 = obs[2, 2:].view(4, 3, 3)
    assert v2[3].tolist() == [[0, 0, 1], [0, 0, 1], [0, 0, 1]]
    assert obs[2, :2].tolist() == pytest.approx([1.0, 2 * 5 / 9 - 1])
    assert td["action", "observation"].shape[-1] == 2  # action agents see only their position


def test_pp_5x5_vision_zero_has_a_boundary_channel_that_is_always_zero():
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(0, 0), (2, 2), (4, 4)]})
    set_targets(env, [(2, 2)])
    td = act(env, td, {})
    assert td["predator", "observation"][0, :, 2:].tolist() == [[1, 0, 0], [1, 1, 0], [1, 0, 0]]


def test_comm_delay_and_episode_start_value():
    env = make("fc-5x5", seed=0, comm_size=26)
    td = env.reset()
    M = 26
    assert td["action", "observation"][0, 0, :2 * M].view(2, M).argmax(-1).tolist() == [0, 0]
    assert td["action", "observation"][0, 0, :2 * M].sum() == 2
    td = act(env, td, {}, messages={"perception": [3, 7], "action": [11]})
    # action0 hears perception0, perception1 (other_perception_0, other_perception_1)
    assert td["action", "observation"][0, 0, :2 * M].view(2, M).argmax(-1).tolist() == [3, 7]
    # perception0 hears action0 (other_action_0) then perception1 (other_perception_0)
    assert td["perception", "observation"][0, 0, :2 * M].view(2, M).argmax(-1).tolist() == [11, 7]
    assert td["perception", "observation"][0, 1, :2 * M].view(2, M).argmax(-1).tolist() == [11, 3]
    td = act(env, td, {}, messages={"perception": [1, 2], "action": [5]})
    assert td["action", "observation"][0, 0, :2 * M].view(2, M).argmax(-1).tolist() == [1, 2]


def test_null_message_is_all_zeros():
    env = make("fc-5x5", seed=0, comm_size=26, null_message=True)
    td = env.reset()
    assert td["action", "observation"][0, 0, :50].abs().sum() == 0
    td = act(env, td, {}, messages={"perception": [25, 4], "action": [0]})
    obs = td["action", "observation"][0, 0, :50].view(2, 25)
    assert obs[0].sum() == 0 and obs[1].argmax() == 4 and obs[1].sum() == 1


def test_simple_fire_spreads_only_every_period():
    env = make("fc-human-easy", seed=0, n_fires=1, fire_propagation_period=3)
    td = env.reset()
    start = env.target.clone()
    env.fx[:, 0] = 4.0
    env.fy[:, 0] = 4.0
    env.target[:] = False
    env.target[:, 4 * 8 + 4] = True
    place(env, {"perception": [(0, 0)] * 3, "action": [(7, 7)] * 2})
    for t in (1, 2):
        td = act(env, td, {})
        assert (env.fx[0].item(), env.fy[0].item()) == (4.0, 4.0), t
    assert start.any()
    moved = False
    for _ in range(30):  # every third step the front random-walks (it may stay by chance)
        for _ in range(3):
            td = act(env, td, {})
        moved |= (env.fx[0].item(), env.fy[0].item()) != (4.0, 4.0)
    assert moved and env.target[0].sum() >= 2


def test_env_does_not_alias_the_callers_message_tensor():
    env = make("pp-5x5", num_envs=2, seed=0, comm_size=26, max_steps=1)
    td = env.reset()
    sent = torch.tensor([[1, 2, 3], [4, 5, 6]])
    td.set(("predator", "message"), sent)
    td.set(("predator", "action"), torch.zeros(2, 3, dtype=torch.long))
    env.step_and_maybe_reset(td)  # every env truncates and resets
    assert sent.tolist() == [[1, 2, 3], [4, 5, 6]]


def test_simple_fire_spread_method_moves_the_fire_now():
    env = make("fc-human-easy", num_envs=3, seed=2, fire_propagation_period=None)
    env.reset()
    before = env.target.clone()
    for _ in range(20):
        env.spread()
    assert (env.target | ~before).all() and (env.target.sum(-1) > before.sum(-1)).any()


def test_own_cell_fire_oracle_shows_each_action_agent_its_cell():
    env = make("fc-10x10", seed=0, own_cell_fire=True)
    plain = make("fc-10x10", seed=0)
    assert env.observation_spec["action", "observation"].shape[-1] == 3
    assert plain.observation_spec["action", "observation"].shape[-1] == 2
    td = env.reset()
    place(env, {"perception": [(0, 0), (0, 9), (9, 0)], "action": [(5, 5), (6, 6), (2, 7)]})
    _quiet_fire(env, [(6, 6), (2, 7)])
    td = act(env, td, {})  # everyone stays; the quiet fire does not move
    obs = td["action", "observation"][0]
    assert obs[:, 2].tolist() == [0.0, 1.0, 1.0]  # (5, 5) is clear, (6, 6) and (2, 7) burn
    td_plain = plain.reset()
    place(plain, {"perception": [(0, 0), (0, 9), (9, 0)], "action": [(5, 5), (6, 6), (2, 7)]})
    _quiet_fire(plain, [(6, 6), (2, 7)])
    td_plain = act(plain, td_plain, {})
    assert torch.equal(obs[:, :2], td_plain["action", "observation"][0])  # the position part is unchanged
    assert torch.equal(td["perception", "observation"][0], td_plain["perception", "observation"][0])


def test_own_cell_fire_label_is_a_key_beside_an_unchanged_observation():
    """``own_cell_fire_label``: the bit as ``("action", "own_cell_fire")`` (which cells burn is set by
    hand), while every observation stays what the plain env gives."""
    env = make("fc-10x10", seed=0, own_cell_fire_label=True)
    plain = make("fc-10x10", seed=0)
    assert env.observation_spec["action", "observation"].shape[-1] == 2
    assert env.observation_spec["action", "own_cell_fire"].shape[-2:] == (3, 1)
    assert ("action", "own_cell_fire") not in plain.observation_spec.keys(True)
    tds = []
    for e in (env, plain):
        td = e.reset()
        place(e, {"perception": [(0, 0), (0, 9), (9, 0)], "action": [(5, 5), (6, 6), (2, 7)]})
        _quiet_fire(e, [(6, 6), (2, 7)])
        tds.append(act(e, td, {}))
    td, td_plain = tds
    assert td["action", "own_cell_fire"][0, :, 0].tolist() == [0.0, 1.0, 1.0]
    for g in ("action", "perception"):
        assert torch.equal(td[g, "observation"], td_plain[g, "observation"])
    # the same bit as the global state's fire plane at each action agent's cell
    pos = td["action", "observation"][0]  # [3, 2] in [-1, 1]
    cx, cy = ((pos + 1) * 9 / 2).round().long().unbind(-1)
    fire_plane = td["state"][0, -1]  # [N (y), N (x)]
    assert fire_plane[cy, cx].tolist() == td["action", "own_cell_fire"][0, :, 0].tolist()
