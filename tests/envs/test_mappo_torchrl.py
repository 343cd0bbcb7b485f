"""examples/mappo_torchrl.py: TorchRL's multi-agent PPO recipe runs on the envs (one tiny iteration), is
reproducible, and its evaluation measures what ``mixture train`` measures."""

import csv
import importlib.util
import json
from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential

from mixture.envs import make
from mixture.experts import make_expert
from mixture.training.evaluation import evaluate as library_evaluate
from mixture.training.evaluation import make_policy_env

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "mappo_torchrl.py"
TINY = ["--frames", "200", "--frames-per-batch", "200", "--num-envs", "10", "--epochs", "2", "--minibatch",
        "100", "--width", "16", "--eval-episodes", "6", "--eval-every", "1"]


@pytest.fixture(scope="module")
def mappo():
    spec = importlib.util.spec_from_file_location("mappo_torchrl", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("env, extra", [("pp-5x5", []), ("fc-5x5", ["--comm-size", "4"])])
def test_one_iteration_runs_and_is_reproducible(mappo, tmp_path, env, extra):
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        result = mappo.main(["--env", env, "--out", str(out), *TINY, *extra])
        with open(out / "metrics.csv") as f:
            timeless = [{k: v for k, v in row.items() if k not in ("train_time_s", "env_steps_per_s")}
                        for row in csv.DictReader(f)]
        runs.append(timeless)
        assert result["frames"] == 200 and result["frames_per_s"] > 0
    assert [r["frames"] for r in runs[0]] == ["0", "200"]  # the untrained policy, then one iteration
    assert runs[0] == runs[1]  # same seed, same curve
    max_steps = make(env).config.max_steps
    assert all(1 <= float(r["episode_len_mean"]) <= max_steps for r in runs[0])
    assert json.loads((tmp_path / "run0" / "config.json").read_text())["env"] == env  # for `mixture plot`


def test_evaluation_of_a_policy_that_never_finishes(mappo):
    """Everybody stays: no predator reaches the prey (distinct placement), so every episode is a failure
    counted at the time limit (20 steps on pp-5x5)."""
    args = mappo.parse_args(["--env", "pp-5x5"])
    env = mappo.make_env(args, 8, seed=3)
    stay = TensorDictModule(lambda obs: torch.full(obs.shape[:-1], 4, dtype=torch.long),
                            in_keys=[("predator", "observation")], out_keys=[("predator", "action")])
    assert mappo.evaluate(stay, env, 20) == {"episode_len_mean": 20.0, "success_rate": 0.0}


def test_evaluation_matches_the_library_evaluation(mappo):
    """Second formula: the library's ``evaluate`` (step by step, its own bookkeeping) on the same episodes of
    the scripted expert gives the same steps-to-finish and success rate."""
    def policy():  # the expert in even envs; everybody stays in odd envs (they fail at the time limit)
        def stay_in_odd(a):
            a = a.clone()
            a[1::2] = 4
            return a

        return TensorDictSequential(make_expert("pp-5x5", seed=1), TensorDictModule(
            stay_in_odd, in_keys=[("predator", "action")], out_keys=[("predator", "action")]))

    args = mappo.parse_args(["--env", "pp-5x5"])
    ours = mappo.evaluate(policy(), mappo.make_env(args, 60, seed=7), 20)
    theirs = library_evaluate(policy(), make_policy_env("pp-5x5", 60, 7))
    assert 0 < ours["success_rate"] < 1  # some episodes end early, some at the limit: both paths exercised
    assert ours["episode_len_mean"] == pytest.approx(theirs["episode_len_mean"], abs=1e-5)
    assert ours["success_rate"] == pytest.approx(theirs["success_rate"], abs=1e-6)
