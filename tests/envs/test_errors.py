import pytest
import torch

from mixture.envs import make


def test_unknown_preset_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="unknown preset 'fc-3x3'.*fc-5x5"):
        make("fc-3x3")


@pytest.mark.parametrize("kw, match", [
    ({"n_fire": 2}, "unknown override 'n_fire'.*n_fires"),
    ({"n_fires": 0}, r"n_fires must be an integer in \[1"),
    ({"n_prey": 2}, "does not apply to preset 'fc-5x5'; use 'n_fires'"),
    ({"n_predator": 2}, "does not apply to preset 'fc-5x5'"),
    ({"vision": -1}, r"vision must be an integer in \[0, 10\]"),
    ({"max_steps": 1.5}, "max_steps must be an integer"),
    ({"n_perception": 30}, r"n_perception must be an integer in \[1, 10\]"),
    ({"null_message": True}, "null_message=True needs comm_size"),
    ({"fire_propagation_period": 3}, "applies only to fc-human"),
    ({"own_cell_fire": 1}, "own_cell_fire must be True or False"),
])
def test_bad_override(kw, match):
    with pytest.raises(ValueError, match=match):
        make("fc-5x5", **kw)


@pytest.mark.parametrize("preset", ["pp-5x5", "pcp-5x5", "fc-human-easy"])
def test_own_cell_fire_is_firecommander_only(preset):
    with pytest.raises(ValueError, match="'own_cell_fire' applies only to the fc-"):
        make(preset, own_cell_fire=True)


def test_too_many_agents_for_the_grid():
    with pytest.raises(ValueError, match="do not fit"):
        make("pp-5x5", map_size=2, n_predator=4)


def _td(env):
    td = env.reset()
    for g, n in zip(env.groups, env.sizes):
        td.set((g, "action"), torch.zeros(env.num_envs, n, dtype=torch.long))
    return td


def test_action_out_of_range_names_key_and_allowed_values():
    env = make("pcp-5x5", num_envs=2)
    td = _td(env)
    td.set(("predator", "action"), torch.tensor([[0, 5], [0, 0]]))
    with pytest.raises(ValueError, match=r"\('predator', 'action'\) holds 5.*0\.\.4"):
        env.step(td)
    td.set(("predator", "action"), torch.tensor([[0, 0], [-1, 0]]))
    with pytest.raises(ValueError, match="holds -1"):
        env.step(td)


def test_wrong_shape_and_dtype():
    env = make("fc-5x5", num_envs=3)
    td = _td(env)
    td.set(("action", "action"), torch.zeros(3, 1, dtype=torch.long))
    td2 = td.clone()
    td2["action"] = td2["action"].clone()
    td2.del_(("action", "action"))
    td2.set(("action", "action"), torch.zeros(3, 1, 2, dtype=torch.long))
    with pytest.raises(ValueError, match=r"has shape \[3, 1, 2\]; expected \[3, 1\]"):
        env.step(td2)
    td.set(("action", "action"), torch.zeros(3, 1, dtype=torch.float32))
    with pytest.raises(ValueError, match="dtype torch.float32; expected an integer"):
        env.step(td)


def test_missing_group():
    env = make("fc-5x5", num_envs=1)
    td = _td(env)
    td.del_(("perception", "action"))
    msg = r"missing action \('perception', 'action'\).*groups: perception, action"
    with pytest.raises(KeyError, match=msg):
        env.step(td)


def test_missing_message_with_comm():
    env = make("fc-5x5", comm_size=26)
    td = _td(env)
    with pytest.raises(KeyError, match="missing action \\('perception', 'message'\\)"):
        env.step(td)


def test_bad_num_envs_and_render_args():
    with pytest.raises(ValueError, match="num_envs must be a positive integer"):
        make("pp-5x5", num_envs=0)
    env = make("pp-5x5")
    env.reset()
    with pytest.raises(ValueError, match="unknown render mode"):
        env.render(0, mode="human")
    with pytest.raises(ValueError, match="index must be in"):
        env.render(3)


def test_one_hot_actions_step_as_their_indices_and_anything_else_is_refused():
    """TorchRL's ``OneHot`` spec draws bool one-hots: they step as their indices; a ``[B, n, high]`` tensor
    that is not one-hot (all zeros, two ones, a 7) is refused naming the key, not read as its argmax."""
    from torchrl.data import OneHot

    idx = torch.tensor([[0, 4, 2], [1, 3, 4]])  # pp-5x5: 3 predators, actions 0..4
    one_hot = torch.nn.functional.one_hot(idx, 5).bool()
    assert OneHot(5, shape=(2, 3, 5)).rand().dtype == torch.bool  # what a OneHot spec hands out
    envs = [make("pp-5x5", num_envs=2, seed=1) for _ in range(2)]
    tds = [e.reset() for e in envs]
    tds[0].set(("predator", "action"), idx)
    tds[1].set(("predator", "action"), one_hot)
    a, b = (e.step(td)["next"] for e, td in zip(envs, tds))
    assert torch.equal(a["state"], b["state"])
    for bad in (torch.zeros(2, 3, 5, dtype=torch.long), one_hot.long() * 7, one_hot | one_hot.roll(1, -1)):
        td = envs[1].reset()
        td.set(("predator", "action"), bad)
        with pytest.raises(ValueError, match=r"\('predator', 'action'\) of shape \[2, 3, 5\] is not one-hot"):
            envs[1].step(td)


def test_a_reset_with_an_all_false_mask_changes_nothing():
    """An all-False ``_reset`` (no env to reset) is a no-op, not a crash on zero rows."""
    from tensordict import TensorDict

    env = make("fc-5x5", num_envs=3, seed=0)
    env.rollout(4, break_when_any_done=False)
    before = env.get_env_state()
    td = env.reset(TensorDict({"_reset": torch.zeros(3, 1, dtype=torch.bool)}, [3]))
    after = env.get_env_state()
    assert all(torch.equal(before[k], after[k]) for k in env.state_names)
    assert before["rng"]["counters"].tolist() == after["rng"]["counters"].tolist()
    assert td.batch_size == torch.Size([3])  # the rows not reset are the caller's (TorchRL's where(~_reset))
