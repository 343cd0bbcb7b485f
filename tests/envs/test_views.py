"""PettingZoo view, rendering and the CLI."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

from mixture.cli import main
from mixture.envs import list_presets, make, to_pettingzoo


@pytest.mark.parametrize("preset", list_presets())
def test_parallel_api(preset):
    parallel_api_test(to_pettingzoo(preset, seed=0), num_cycles=60)


def test_parallel_api_with_comm():
    parallel_api_test(to_pettingzoo("pcp-5x5", seed=0, comm_size=26), num_cycles=60)


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL")
@pytest.mark.parametrize("preset", ["pp-10x10", "pcp-10x10", "fc-5x5"])
def test_pettingzoo_wrapper_yields_the_same_groups(preset):
    env = make(preset)
    wrapped = PettingZooWrapper(to_pettingzoo(preset, seed=0), categorical_actions=True)
    assert set(wrapped.group_map) == set(env.groups)
    for g, n in zip(env.groups, env.sizes):
        assert wrapped.group_map[g] == [f"{g}_{i}" for i in range(n)]
        assert wrapped.observation_spec[g, "observation"].shape == (n, env.config.obs_dim(g))
    check_env_specs(wrapped)


def test_pettingzoo_matches_the_torch_env():
    pz = to_pettingzoo("fc-5x5", seed=5)
    obs, _ = pz.reset(seed=5)
    td = make("fc-5x5", seed=5).reset()
    assert np.allclose(obs["perception_1"], td["perception", "observation"][0, 1].numpy())
    assert pz.state().shape == (3, 5, 5)


def test_render_ansi_and_rgb():
    env = make("fc-5x5", seed=0)
    env.reset()
    text = env.render(0, mode="ansi")
    lines = text.splitlines()
    assert len(lines) == 6 and all(len(line) == 5 for line in lines[1:])
    assert sum(line.count("S") for line in lines[1:]) >= 1 and "*" in text
    img = env.render(0, mode="rgb_array")
    assert img.shape == (80, 80, 3) and img.dtype == np.uint8
    assert (img == np.array([230, 50, 30], dtype=np.uint8)).all(-1).any()  # a burning cell is drawn
    pz = to_pettingzoo("pp-5x5", seed=0, render_mode="ansi")
    pz.reset()
    assert isinstance(pz.render(), str)


def test_cli_envs_and_rollout(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    for p in list_presets():
        assert p in out
    assert "perception x2: 38/5, action x1: 2/6" in out
    assert main(["rollout", "pp-5x5", "--episodes", "3", "--render", "ansi"]) == 0
    out = capsys.readouterr().out
    assert out.count("episode ") == 3 and "mean_steps=" in out
    assert main(["rollout", "nope"]) == 2
    assert "unknown preset 'nope'" in capsys.readouterr().err


def test_cli_envs_refuses_comm_size_zero(capsys):
    """``--comm-size 0`` was read as "not given" and printed the sizes without messages."""
    assert main(["envs", "--comm-size", "0"]) == 2
    assert "comm_size" in capsys.readouterr().err
    assert main(["envs", "--comm-size", "26"]) == 0
