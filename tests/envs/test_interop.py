"""What other people's code expects of the envs (issue 16): ``group_map``, infos at reset, bounds,
``state_space``, PettingZoo constructors, a flat state for MLP critics and the joint action-message option."""

import itertools

import numpy as np
import pytest
import torch
from envtools import act, place, set_targets
from tensordict import is_tensor_collection
from torchrl.envs import FlattenObservation, TransformedEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP

from mixture.envs import JointMessageAction, list_presets, make, to_pettingzoo
from mixture.envs import pettingzoo as mpz
from mixture.errors import InputError

pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL")


# ---------------------------------------------------------------- group_map
def test_group_map_hand_written():
    assert make("pp-5x5").group_map == {"predator": ["predator_0", "predator_1", "predator_2"]}
    assert make("fc-5x5").group_map == {"perception": ["perception_0", "perception_1"],
                                        "action": ["action_0"]}
    assert make("pcp-10x10", n_capture=2).group_map == {
        "predator": ["predator_0", "predator_1", "predator_2"], "capture": ["capture_0", "capture_1"]}


@pytest.mark.parametrize("preset", list_presets())
def test_group_map_matches_the_groups_and_the_pettingzoo_agents(preset):
    env = make(preset, num_envs=2)
    assert list(env.group_map) == list(env.groups)
    assert [len(v) for v in env.group_map.values()] == env.sizes
    par = mpz.parallel_env(preset, seed=0)
    assert par.possible_agents == list(itertools.chain(*env.group_map.values()))


@pytest.mark.parametrize("preset", ["pp-5x5", "pcp-5x5", "fc-human-easy"])
def test_torchrl_pettingzoo_wrapper_rebuilds_the_same_group_map(preset):
    wrapped = PettingZooWrapper(env=mpz.parallel_env(preset, seed=0), categorical_actions=True)
    assert wrapped.group_map == make(preset).group_map


# ---------------------------------------------------------------- infos at reset
@pytest.mark.parametrize("preset", list_presets())
def test_reset_returns_the_step_info_keys(preset):
    env = make(preset, num_envs=2, seed=0)
    td = env.reset()
    td.update(env.full_action_spec.rand())
    nxt = env.step(td)["next"]
    root = lambda t: {k for k in t.keys() if not is_tensor_collection(t.get(k))}  # noqa: E731
    assert root(td.exclude(*env.action_keys)) == root(nxt)  # native: same root entries at reset and step
    assert set(env.info_keys) <= root(nxt)
    par = mpz.parallel_env(preset, seed=0)
    _, infos0 = par.reset()
    _, _, _, _, infos1 = par.step({a: par.action_space(a).sample() for a in par.agents})
    assert set(infos0) == set(infos1) == set(par.possible_agents)
    for a in par.possible_agents:
        assert set(infos0[a]) == set(infos1[a]) == set(env.info_keys)
    first = par.possible_agents[0]
    assert infos0[first]["episode_len"] == 0 and infos1[first]["episode_len"] == 1


def test_torchrl_pettingzoo_wrapper_keeps_episode_len_and_won():
    """Through TorchRL's own ``PettingZooWrapper`` the infos arrive as ``(g, "info", key)``. Expected values
    from the episode bookkeeping alone: ``episode_len`` counts steps since the last reset, ``won`` equals
    ``terminated``."""
    # one predator on a 2x2 grid: random moves find the prey within the 6-step limit in some episodes only
    par = to_pettingzoo("pp-5x5", seed=0, max_steps=6, map_size=2, n_predator=1)
    wrapped = PettingZooWrapper(env=par, categorical_actions=True)
    check_env_specs(wrapped)
    torch.manual_seed(0)
    td = wrapped.rollout(40, break_when_any_done=False)
    lens = td["next", "predator", "info", "episode_len"]  # [T, n_agents], equal across agents
    won = td["next", "predator", "info", "won"]
    done = td["next", "done"][:, 0]
    expected, t = [], 0
    for d in done.tolist():
        t += 1
        expected.append(t)
        if d:
            t = 0
    assert lens.tolist() == [[e] for e in expected]
    assert (won.bool() == td["next", "terminated"]).all()
    assert td["next", "terminated"].any() and td["next", "truncated"].any()  # both endings were seen
    assert td["predator", "info", "episode_len"][0].tolist() == [0.0]  # from reset()


def test_infos_follow_the_counters_of_fire_commander():
    par = mpz.parallel_env("fc-5x5", seed=0)
    _, infos = par.reset()
    inner = par.env
    assert infos["action_0"] == {"episode_len": 0, "won": False, "num_extinguished": 0,
                                 "num_burning": int(inner.target[0].sum())}


# ---------------------------------------------------------------- bounds and state_space
def test_observation_bounds_hand_computed():
    env = make("pp-5x5", comm_size=26)  # 2 senders x 26 one-hot, pos (2), vision 3 channels x 1 cell
    low, high = env.observation_bounds("predator")
    assert low.tolist() == [0.0] * 52 + [-1.0, -1.0] + [0.0] * 3
    assert high.tolist() == [1.0] * 57
    low, high = make("fc-5x5").observation_bounds("action")  # pos only
    assert low.tolist() == [-1.0, -1.0] and high.tolist() == [1.0, 1.0]


@pytest.mark.parametrize("preset", list_presets())
@pytest.mark.parametrize("kw", [{}, {"comm_size": 26}, {"comm_size": 5, "null_message": True}])
def test_native_spec_and_pettingzoo_spaces_have_the_same_bounds(preset, kw):
    env = make(preset, num_envs=4, seed=1, **kw)
    par = mpz.parallel_env(preset, seed=1, **kw)
    for g, names in env.group_map.items():
        space = env.observation_spec[g, "observation"].space
        box = par.observation_space(names[-1])
        assert np.array_equal(space.low[0, 0].numpy(), box.low) and np.array_equal(space.high[0, 0].numpy(),
                                                                                     box.high)
    assert np.array_equal(env.observation_spec["state"].space.high[0].numpy(), par.state_space.high)
    assert np.array_equal(env.observation_spec["state"].space.low[0].numpy(), par.state_space.low)
    td = env.rollout(30, break_when_any_done=False)
    for g in env.groups:  # what the env emits lies inside the declared bounds
        assert env.observation_spec[g, "observation"].is_in(td["next", g, "observation"][:, -1])
        space = env.observation_spec[g, "observation"].space
        obs = td["next", g, "observation"]
        assert (obs >= space.low[0, 0]).all() and (obs <= space.high[0, 0]).all()
    assert (td["next", "state"] <= env.observation_spec["state"].space.high[0]).all()


def test_state_space_hand_computed():
    # planes: agents per group (they may share a cell: up to the team size), then the 0/1 target plane
    assert mpz.parallel_env("pp-5x5").state_space.high[:, 0, 0].tolist() == [3.0, 1.0]
    space = mpz.parallel_env("fc-10x10").state_space
    assert space.shape == (3, 10, 10) and space.high[:, 4, 7].tolist() == [3.0, 3.0, 1.0]
    assert (space.low == 0).all()
    env = make("pp-5x5", seed=0)
    td = env.reset()
    place(env, {"predator": [(1, 1), (1, 1), (1, 1)]})
    set_targets(env, [(1, 1)])
    td = act(env, td, {"predator": [4, 4, 4]})
    assert td["state"][0, 0, 1, 1] == 3 and env.observation_spec["state"].is_in(td["state"])


# ---------------------------------------------------------------- constructors
def test_max_cycles_is_the_time_limit():
    par = mpz.parallel_env("pp-10x10", max_cycles=3, seed=0)
    par.reset()
    for t in range(3):
        _, _, term, trunc, infos = par.step({a: 4 for a in par.agents})  # everyone stays: no success
        assert all(trunc.values()) == (t == 2) and not any(term.values())
    assert par.agents == [] and infos["predator_0"]["episode_len"] == 3
    aec = mpz.env("pp-10x10", max_cycles=3, seed=0)
    aec.reset()
    steps = 0
    for _agent in aec.agent_iter():
        *_, term, trunc, _ = aec.last()
        aec.step(None if term or trunc else 4)
        steps += 1
    assert steps == 6 * 3 + 6  # 6 predators act 3 times, then each takes its final step(None)


@pytest.mark.parametrize("kw, match", [
    ({"max_cycles": 0}, "max_cycles must be a positive integer"),
    ({"max_cycles": 2.5}, "max_cycles must be a positive integer"),
    ({"max_cycles": 4, "max_steps": 4}, "give max_cycles or max_steps"),
    ({"joint_action": True}, "joint_action=True needs the message channel"),
    ({"render_mode": "window"}, "unknown render_mode 'window'.*'human'"),
    ({"n_fire": 2}, "unknown override 'n_fire'"),
])
def test_constructor_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        mpz.parallel_env("fc-5x5", **kw)


def test_seed_reproduces_the_episode_and_the_sampled_actions():
    def play(**kw):
        par = mpz.parallel_env("fc-5x5", seed=3, comm_size=4, **kw)
        obs, _ = par.reset()
        out = [obs]
        while par.agents:
            out.append(par.step({a: par.action_space(a).sample() for a in par.agents})[0])
        return out

    a, b = play(), play()
    assert len(a) == len(b) and all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in x)


def test_human_render_mode_prints_the_text_frame(capsys):
    par = mpz.parallel_env("pp-5x5", seed=0, render_mode="human")
    par.reset()
    assert par.render() is None
    out = capsys.readouterr().out
    assert out.strip() == par.env.render(0, mode="ansi")


# ---------------------------------------------------------------- joint action-message
def test_pettingzoo_joint_action_equals_the_dict_action():
    M = 26
    joint = mpz.parallel_env("fc-5x5", seed=4, comm_size=M, joint_action=True)
    split = mpz.parallel_env("fc-5x5", seed=4, comm_size=M)
    assert joint.action_space("perception_0").n == 5 * 26 and joint.action_space("action_0").n == 6 * 26
    joint.reset(), split.reset()
    gen = np.random.default_rng(0)
    while joint.agents:
        acts = {a: (int(gen.integers(6 if a.startswith("action") else 5)), int(gen.integers(M)))
                for a in joint.agents}
        o1, r1, *_ = joint.step({a: m_a * M + m for a, (m_a, m) in acts.items()})
        o2, r2, *_ = split.step({a: {"action": m_a, "message": m} for a, (m_a, m) in acts.items()})
        assert all(np.array_equal(o1[k], o2[k]) for k in o2) and r1 == r2
    with pytest.raises(ValueError, match=r"joint actions of group 'action' must be in \[0, 155\]"):
        joint.reset()
        joint.step({"perception_0": 0, "perception_1": 0, "action_0": 156})


def test_joint_message_action_transform_spec_and_steps():
    base = make("fc-5x5", num_envs=3, seed=2, comm_size=26)
    env = TransformedEnv(make("fc-5x5", num_envs=3, seed=2, comm_size=26), JointMessageAction())
    assert env.full_action_spec["perception", "action"].n == 5 * 26
    assert env.full_action_spec["action", "action"].n == 6 * 26
    assert ("perception", "message") not in env.full_action_spec.keys(True)
    check_env_specs(env)
    env.set_seed(2), base.set_seed(2)
    td, ref = env.reset(), base.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(12):
        for g, n_act in (("perception", 5), ("action", 6)):
            a = torch.randint(0, n_act, (3, td[g, "observation"].shape[1]), generator=gen)
            m = torch.randint(0, 26, a.shape, generator=gen)
            td[g, "action"], ref[g, "action"], ref[g, "message"] = a * 26 + m, a, m
        out, td = env.step_and_maybe_reset(td)
        out_ref, ref = base.step_and_maybe_reset(ref)
        assert (out["next"] == out_ref["next"]).all()  # observations carry the decoded messages
        assert ("perception", "message") not in out.keys(True)  # the caller's data keeps the joint action
        assert (out["perception", "action"] == out_ref["perception", "action"] * 26
                + out_ref["perception", "message"]).all()


def test_joint_message_action_errors():
    with pytest.raises(ValueError, match="needs an env with the message channel"):
        _ = TransformedEnv(make("fc-5x5"), JointMessageAction()).full_action_spec
    with pytest.raises(ValueError, match=r"\['capture'\] have no 'message' action; allowed groups: percep"):
        _ = TransformedEnv(make("fc-5x5", comm_size=4), JointMessageAction(["capture"])).full_action_spec
    env = TransformedEnv(make("fc-5x5", comm_size=4), JointMessageAction())
    td = env.reset()
    td.update(env.full_action_spec.zero())
    td["action", "action"] += 24
    with pytest.raises(ValueError, match=r"allowed joint values are 0\.\.23 \(action \* 4 \+ message"):
        env.step(td)


# ---------------------------------------------------------------- flat state for MLP critics
def test_flat_state_recipe_feeds_an_mlp_critic():
    """The documented recipe: TorchRL's ``FlattenObservation`` adds ``state_flat`` ``[B, (G+1)*N*N]``,
    channel-major: entry ``c*N*N + y*N + x`` is plane ``c`` at cell ``(x, y)``."""
    env = TransformedEnv(make("fc-5x5", num_envs=2, seed=0),
                         FlattenObservation(-3, -1, in_keys=["state"], out_keys=["state_flat"]))
    assert env.observation_spec["state_flat"].shape == (2, 3 * 5 * 5)
    check_env_specs(env)
    base = env.base_env
    td = env.reset()
    place(base, {"perception": [(4, 1), (0, 3)], "action": [(2, 2)]}, index=1)
    set_targets(base, [(0, 0)], index=1)
    td = act(env, td, {"perception": [4, 4], "action": [4]})
    flat = td["state_flat"][1]
    on = sorted(i for i in range(75) if flat[i] > 0)
    # perception at (4,1) -> 0*25 + 1*5 + 4 = 9, (0,3) -> 15; action at (2,2) -> 25 + 12 = 37; fire at
    # (0,0) -> 50, plus whatever the spread lit after the step (plane 2 only)
    assert on[:3] == [9, 15, 37] and 50 in on and all(i >= 50 for i in on[3:])
    critic = MLP(in_features=env.observation_spec["state_flat"].shape[-1], out_features=1, num_cells=[16])
    rollout = env.rollout(5, break_when_any_done=False)
    assert critic(rollout["state_flat"]).shape == (2, 5, 1)


# ---------------------------------------------------------------- transforms, reset(seed), dtype, device
@pytest.mark.parametrize("transform", ["CatFrames", "FlattenObservation", "DTypeCastTransform", "Unsqueeze"])
def test_transforms_that_replace_entries_survive_partial_resets(transform):
    """A 2x2 map with one predator and 6 steps: episodes end at different times, so TorchRL resets some
    envs only. A transform that replaces the entries of what ``_reset`` returns must not reach the env's
    own buffer (each of these crashed at the next partial reset, or grew a dimension every reset)."""
    from torchrl.envs import CatFrames, DTypeCastTransform, UnsqueezeTransform

    make_t = {"CatFrames": lambda: CatFrames(N=4, dim=-1, in_keys=[("predator", "observation")],
                                               reset_key="_reset"),
              "FlattenObservation": lambda: FlattenObservation(-3, -1, in_keys=["state"]),
              "DTypeCastTransform": lambda: DTypeCastTransform(torch.float32, torch.float64,
                                                               in_keys=["state"]),
              "Unsqueeze": lambda: UnsqueezeTransform(-1, in_keys=["state"])}[transform]
    torch.manual_seed(0)
    env = TransformedEnv(make("pp-5x5", num_envs=4, seed=0, map_size=2, n_predator=1, max_steps=6), make_t())
    roll = env.rollout(40, break_when_any_done=False)
    done = roll["next", "done"].squeeze(-1)
    assert done.any(-1).all() and not done.all(-1).all()  # some steps end a few episodes, not all
    assert env.base_env._reset_buffer["state"].shape == (4, 2, 2, 2)  # the env's buffer untouched
    if transform == "Unsqueeze":
        assert roll["state"].shape == (4, 40, 2, 2, 2, 1)


def test_reset_seed_reseeds_like_set_seed_and_unknown_arguments_are_refused():
    env = make("fc-5x5", num_envs=3, seed=0)
    a = env.reset(seed=5)["state"]
    env.rollout(7, break_when_any_done=False)
    b = env.reset(seed=5)["state"]
    c = make("fc-5x5", num_envs=3, seed=5).reset()["state"]
    assert torch.equal(a, b) and torch.equal(a, c)
    assert not torch.equal(a, env.reset(seed=6)["state"])
    with pytest.raises(InputError, match=r"unknown arguments \['foo'\]; allowed: seed"):
        env.reset(foo=1)


@pytest.mark.parametrize("preset", ["pp-5x5", "pcp-5x5", "fc-5x5"])
def test_envs_are_float32_whatever_the_default_dtype(preset):
    prev = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        env = make(preset, num_envs=3, seed=0)
        check_env_specs(env)
        roll = env.rollout(5, break_when_any_done=False)
    finally:
        torch.set_default_dtype(prev)
    assert roll["state"].dtype == torch.float32 and env.observation_spec["state"].dtype == torch.float32
    g = env.groups[0]
    assert roll["next", g, "reward"].dtype == torch.float32


def test_device_none_is_the_cpu_as_in_torchrl():
    assert make("pp-5x5", device=None).device == torch.device("cpu")


def test_joint_message_action_refuses_a_misshapen_or_one_hot_joint_action():
    env = TransformedEnv(make("pp-5x5", num_envs=2, seed=0, comm_size=4), JointMessageAction())
    td = env.reset()
    one_hot = torch.nn.functional.one_hot(torch.zeros(2, 3, dtype=torch.long), 20)
    for bad in (torch.full((2, 3, 1), 13), one_hot):
        td["predator", "action"] = bad
        with pytest.raises(InputError, match=r"expected \[2, 3\] \(num_envs, n_agents\) of int64 joint "
                                             r"indices in \[0, 19\]"):
            env.step(td)


def test_moving_an_env_to_another_device_is_refused_not_half_done():
    """``EnvBase.to`` moves the specs but not the env's plain state tensors: to its own device it is a no-op,
    to another one (here ``meta``, which needs no GPU) a clear error."""
    env = make("pp-5x5", num_envs=2)
    assert env.to("cpu") is env
    with pytest.raises(InputError, match=r"keeps its state on cpu; build it on the new device instead"):
        env.to("meta")
    assert env.observation_spec["state"].device == torch.device("cpu")


@pytest.mark.parametrize("seed", [-1, 2**62, 1.5, True])
def test_a_seed_outside_its_range_is_refused_naming_it(seed):
    with pytest.raises(InputError, match=r"seed must be an integer in \[0, 2\*\*62\)"):
        make("pp-5x5", seed=seed)
    with pytest.raises(InputError, match=r"seed must be an integer in \[0, 2\*\*62\)"):
        make("pp-5x5", num_envs=2).set_block_seeds([0, seed])
