import pytest
import torch
from torchrl.envs.utils import check_env_specs

from mixture.envs import list_presets, make, resolve


@pytest.mark.parametrize("preset", list_presets())
@pytest.mark.parametrize("num_envs", [1, 7])
@pytest.mark.parametrize("comm", [None, "comm", "null"])
def test_check_env_specs(preset, num_envs, comm):
    kw = {} if comm is None else {"comm_size": 26, "null_message": comm == "null"}
    env = make(preset, num_envs=num_envs, seed=0, **kw)
    check_env_specs(env)


@pytest.mark.parametrize("preset", list_presets())
def test_observation_sizes_follow_spec(preset):
    cfg = resolve(preset)
    env = make(preset, num_envs=3, seed=0)
    td = env.reset()
    assert env.groups == cfg.groups
    for g, n in cfg.teams.items():
        assert td[g, "observation"].shape == (3, n, cfg.obs_dim(g))
        assert env.action_spec[g, "action"].n == cfg.n_actions(g)
    assert td["state"].shape == (3, len(cfg.teams) + 1, cfg.map_size, cfg.map_size)


# Encoded sizes of the original (docs/original.md#encoded-sizes): no comm / with the 26-message comm
# option, no null message.
SIZES = {
    "pp-5x5": {"predator": (5, 57)}, "pp-10x10": {"predator": (29, 159)}, "pp-20x20": {"predator": (77, 311)},
    "pcp-5x5": {"predator": (6, 58), "capture": (2, 54)},
    "pcp-10x10": {"predator": (38, 168), "capture": (2, 132)},
    "pcp-20x20": {"predator": (102, 336), "capture": (2, 236)},
    "fc-5x5": {"perception": (38, 90), "action": (2, 54)},
    "fc-10x10": {"perception": (38, 168), "action": (2, 132)},
    "fc-20x20": {"perception": (102, 336), "action": (2, 236)},
}


@pytest.mark.parametrize("preset", list(SIZES))
def test_encoded_sizes_table(preset):
    plain, comm = make(preset).reset(), make(preset, comm_size=26).reset()
    for g, (d, dc) in SIZES[preset].items():
        assert plain[g, "observation"].shape[-1] == d
        assert comm[g, "observation"].shape[-1] == dc


def test_null_message_width():
    td = make("fc-5x5", comm_size=26, null_message=True).reset()
    assert td["action", "observation"].shape[-1] == 2 + 2 * 25
    assert torch.all(td["action", "observation"][..., :50] == 0)


@pytest.mark.parametrize("preset", list_presets())
@pytest.mark.parametrize("comm", [False, True])
def test_step_output_needs_no_torchrl_completion(preset, comm):
    """``GridEnv._step_proc_data`` skips TorchRL's generic reward reshaping and done completion: the step's
    output must already be exactly what that completion would make of it."""
    from torchrl.envs import EnvBase

    env = make(preset, num_envs=3, seed=0, **({"comm_size": 5} if comm else {}))
    td = env.reset()
    td.update(env.action_spec.rand())
    raw = env._step(td)
    keys = {k: (v.shape, v.dtype) for k, v in raw.items(True, True)}
    done = EnvBase._step_proc_data(env, raw.clone())
    assert {k: (v.shape, v.dtype) for k, v in done.items(True, True)} == keys
    assert (done == raw).all()
    assert env.run_type_checks is False and env._step_proc_data(raw) is raw
