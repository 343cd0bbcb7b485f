"""The PettingZoo view steps exactly like the native batched env, over whole episodes and resets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mixture.envs import make, to_pettingzoo


@pytest.mark.parametrize("preset, kw", [("pp-5x5", {}), ("pcp-10x10", {}), ("fc-5x5", {}),
                                        ("fc-human-easy", {}), ("fc-5x5", {"comm_size": 4}),
                                        ("pcp-5x5", {"comm_size": 26, "null_message": True})])
def test_pettingzoo_steps_like_the_native_env_over_whole_episodes(preset, kw):
    pz = to_pettingzoo(preset, seed=11, **kw)
    native = make(preset, num_envs=1, seed=11, **kw)
    gen = torch.Generator().manual_seed(0)
    M = native.comm_size
    for _episode in range(3):
        obs, infos = pz.reset()
        td = native.reset()
        for _t in range(native.config.max_steps):
            for a, (g, i) in pz._index.items():  # observations agree agent by agent
                np.testing.assert_array_equal(obs[a], td[g, "observation"][0, i].numpy())
            assert infos[pz.possible_agents[0]] == {k: td[k].item() for k in native.info_keys}
            actions = {}
            for g, names in native.group_map.items():
                a = torch.randint(native.config.n_actions(g), (1, len(names)), generator=gen)
                td[g, "action"] = a
                if M:
                    m = torch.randint(M, (1, len(names)), generator=gen)
                    td[g, "message"] = m
                for i, name in enumerate(names):
                    actions[name] = ({"action": int(a[0, i]), "message": int(m[0, i])} if M else int(a[0, i]))
            obs, rew, term, trunc, infos = pz.step(actions)
            nxt = native.step(td)["next"]
            for a, (g, i) in pz._index.items():
                assert rew[a] == pytest.approx(float(nxt[g, "reward"][0, i]))
                assert term[a] == bool(nxt["terminated"]) and trunc[a] == bool(nxt["truncated"])
            td = nxt
            if bool(nxt["done"]):
                assert pz.agents == []
                break
        else:
            pytest.fail("the episode outlived max_steps")

def test_pettingzoo_view_refuses_float_bool_and_misshapen_actions():
    """The native env refuses float / bool actions naming the key; the view used to cut them with int()."""
    from mixture.envs import pettingzoo as mpz
    from mixture.errors import InputError

    p = mpz.parallel_env("pp-5x5", seed=0)
    p.reset()
    for bad in (1.7, True, "1"):
        with pytest.raises(InputError, match=r"action of agent 'predator_0' must be an integer index"):
            p.step({a: bad for a in p.agents})
    p.step({a: np.int64(1) for a in p.agents})  # numpy integers (what Discrete.sample gives) are fine
    p.step({a: np.array(2) for a in p.agents})
    c = mpz.parallel_env("pp-5x5", seed=0, comm_size=26)
    c.reset()
    dict_form = r"must be a dict \{'action': int, 'message': int\}.*joint_action=True"
    with pytest.raises(InputError, match=dict_form):
        c.step({a: 1 for a in c.agents})
    with pytest.raises(InputError, match=r"message of agent 'predator_0' must be an integer index"):
        c.step({a: {"action": 1, "message": 0.5} for a in c.agents})
    j = mpz.parallel_env("pp-5x5", seed=0, comm_size=26, joint_action=True)
    j.reset()
    with pytest.raises(InputError, match=r"action of agent 'predator_0' must be an integer index"):
        j.step({a: {"action": 1, "message": 0} for a in j.agents})
