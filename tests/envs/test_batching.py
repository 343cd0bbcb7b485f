"""A batched env equals B single envs with the same per-env seeds; partial resets leave others alone."""

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from mixture.envs import list_presets, make


def _random_actions(env, gen):
    return {g: torch.randint(0, env.config.n_actions(g), (env.num_envs, n), generator=gen)
            for g, n in zip(env.groups, env.sizes)}


def _run(env, actions_per_step):
    td = env.reset()
    frames = []
    for acts in actions_per_step:
        for g, a in acts.items():
            td.set((g, "action"), a)
        if env.comm_size:
            for g in env.groups:
                td.set((g, "message"), (acts[g] * 5) % env.comm_size)
        out, td = env.step_and_maybe_reset(td)
        frames.append(out.exclude("next").update({"next": out["next"]}).clone())
    return torch.stack(frames, dim=1)


@settings(max_examples=12, deadline=None)
@given(preset=st.sampled_from(list_presets()), num_envs=st.integers(2, 5), seed=st.integers(0, 2**20),
       steps=st.integers(1, 45), comm=st.booleans())
def test_batched_equals_single_envs(preset, num_envs, seed, steps, comm):
    kw = {"comm_size": 26} if comm else {}
    batched = make(preset, num_envs=num_envs, seed=seed, **kw)
    gen = torch.Generator().manual_seed(seed)
    acts = [_random_actions(batched, gen) for _ in range(steps)]
    ref = _run(batched, acts)
    for i in range(num_envs):
        single = make(preset, num_envs=1, seed=seed + i, **kw)
        got = _run(single, [{g: a[i : i + 1] for g, a in s.items()} for s in acts])
        assert (got == ref[i : i + 1]).all(), (preset, i)


def test_same_seed_same_rollout_and_different_seed_differs():
    def rollout(seed):
        torch.manual_seed(123)  # random actions from the global RNG; the env uses its own streams
        env = make("fc-10x10", num_envs=4, seed=seed)
        return env.rollout(30, break_when_any_done=False)

    a, b, c = rollout(1), rollout(1), rollout(2)
    assert (a == b).all()
    assert not (a["next", "state"] == c["next", "state"]).all()


def test_set_seed_reproduces():
    env = make("fc-5x5", num_envs=3)
    env.set_seed(7)
    first = env.reset()["state"].clone()
    env.set_seed(7)
    assert (env.reset()["state"] == first).all()


def test_partial_reset_leaves_other_envs_untouched():
    env = make("fc-10x10", num_envs=4, seed=0)
    env.rollout(5, break_when_any_done=False)
    names = ["x", "y", "t", "won", "target", "fx", "fy", "alive", "spread_rate", "wind_speed", "wind_dir",
             "num_extinguished"]
    before = {n: getattr(env, n).clone() for n in names}
    counters = env.rng.counters.clone()
    mask = torch.tensor([[False], [True], [False], [False]])
    td = env.reset(TensorDict({"_reset": mask}, batch_size=[4]))
    for n in names:
        after = getattr(env, n)
        keep = torch.tensor([0, 2, 3])
        assert (after[keep] == before[n][keep]).all(), n
    assert env.t[1] == 0 and td["episode_len"][1].item() == 0
    assert (env.rng.counters[[0, 2, 3]] == counters[[0, 2, 3]]).all()


def test_env_state_round_trip_continues_identically():
    torch.manual_seed(0)
    env = make("fc-10x10", num_envs=3, seed=4)
    env.rollout(7, break_when_any_done=False)
    saved = env.get_env_state()
    torch.manual_seed(1)
    a = env.rollout(20, break_when_any_done=False, auto_reset=False, tensordict=env._output(None))
    env.set_env_state(saved)
    torch.manual_seed(1)
    b = env.rollout(20, break_when_any_done=False, auto_reset=False, tensordict=env._output(None))
    assert (a == b).all()
