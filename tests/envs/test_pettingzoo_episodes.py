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
