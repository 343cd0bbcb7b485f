"""Scripted keys -> recording -> dataset -> ``mixture train``: both conditions, every method, the env from
the dataset's metadata."""

from __future__ import annotations

import json

import pytest
from gametools import play_auto

from mixture.cli import main
from mixture.data import DatasetError
from mixture.training.config import make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import Trainer, load_run

#: Tiny budgets (the flags of tests/training/trainopts.py's TINY that ``mixture train`` has).
TINY_FLAGS = ["--iterations", "2", "--num-envs", "8", "--frames-per-batch", "128", "--eval-every", "1",
              "--eval-episodes", "4", "--segments-per-minibatch", "4", "--width", "16", "--no-progress"]
#: The easy map's team: 3 quadcopters + 2 ground robots; observation widths without messages (docs/envs.md):
#: a quadcopter sees its position (2) and 4 channels of its 3x3 view (36), a ground robot its position only.
TEAM, BASE_OBS = 5, {"perception": 2 + 4 * 9, "action": 2}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """One dataset per condition, each converted from two games played with scripted keys."""
    root = tmp_path_factory.mktemp("human_train")
    out = {}
    for cond in ("nocomm", "withcomm"):
        rec = root / f"rec_{cond}"
        for seed in (1, 2):
            play_auto("easy", cond, seed=seed, out_dir=rec, message="31")  # "heading to quadrant 1"
        ds = root / f"ds_{cond}"
        assert main(["convert-recordings", str(rec), "--out", str(ds)]) == 0
        out[cond] = ds
    return out


def _train(ds, algo, run, *extra):
    return main(["train", "--demos", str(ds), "--algo", algo, "--out", str(run), *TINY_FLAGS, *extra])


@pytest.mark.parametrize("algo", ["mixture", "ma-gail", "nc-ma-gail", "bc-dc", "marl"])
def test_withcomm_dataset_trains_every_method(datasets, tmp_path, algo, capsys):
    run = tmp_path / "run"
    assert _train(datasets["withcomm"], algo, run) == 0, capsys.readouterr().err
    cfg = json.loads((run / "config.json").read_text())
    # the env came from the dataset: its preset and its message channel (26 messages, 25 = null = zeros)
    assert cfg["env"] == "fc-human-easy"
    assert cfg["env_overrides"] == {"comm_size": 26, "null_message": True}
    assert [r["iteration"] for r in read_metrics(run / "metrics.csv")] == [0, 1, 2]
    # each robot receives the other 4 robots' messages, 25 one-hot slots each (the null message is zeros)
    _, policy, _ = load_run(run)
    from mixture.training.evaluation import make_policy_env
    from mixture.training.trainer import env_overrides

    loaded = make_config(**{k: cfg[k] for k in ("env", "algo")}, env_overrides=cfg["env_overrides"])
    env = make_policy_env(loaded.env, 2, 0, [policy.make_tensordict_primer()], **env_overrides(loaded))
    for g, base in BASE_OBS.items():
        assert env.observation_spec[g, "observation"].shape[-1] == base + (TEAM - 1) * 25
    assert main(["eval", str(run), "--episodes", "2"]) == 0  # eval rebuilds the same env from config.json


@pytest.mark.parametrize("algo", ["mixture", "nc-ma-gail", "bc-dc"])
def test_nocomm_dataset_trains(datasets, tmp_path, algo, capsys):
    run = tmp_path / "run"
    assert _train(datasets["nocomm"], algo, run) == 0, capsys.readouterr().err
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["env"] == "fc-human-easy" and cfg["env_overrides"] == {}
    assert [r["iteration"] for r in read_metrics(run / "metrics.csv")] == [0, 1, 2]


def test_methods_that_learn_messages_refuse_a_set_without(datasets, tmp_path, capsys):
    assert _train(datasets["nocomm"], "ma-gail", tmp_path / "run") == 2
    err = capsys.readouterr().err
    assert "learns the demonstrators' messages" in err and "comm_size: dataset None" in err
    assert "--mode withcomm" in err


def test_a_mismatch_the_user_asks_for_is_refused_with_the_fields(datasets, tmp_path, capsys):
    # another level than the dataset's
    assert _train(datasets["withcomm"], "mixture", tmp_path / "a", "--env", "fc-human-moderate") == 2
    err = capsys.readouterr().err
    for field in ("preset: dataset 'fc-human-easy', env 'fc-human-moderate'", "map_size: dataset 8, env 10",
                  "n_targets: dataset 1, env 5"):
        assert field in err
    # another message channel than the dataset's (Python API: an explicit env override wins, then is refused)
    cfg = make_config("fc-human-easy", "mixture", demos=str(datasets["withcomm"]),
                      env_overrides={"null_message": False}, iterations=1)
    with pytest.raises(DatasetError, match="null_message: dataset True, env False"):
        Trainer(cfg, tmp_path / "b")
    cfg = make_config("fc-human-easy", "nc-ma-gail", demos=str(datasets["nocomm"]),
                      env_overrides={"comm_size": 26, "null_message": True}, iterations=1)
    with pytest.raises(DatasetError, match="comm_size: dataset None, env 26"):
        Trainer(cfg, tmp_path / "c")


def test_train_without_env_or_demos_is_a_clear_error(capsys):
    assert main(["train", "--algo", "mixture"]) == 2
    assert "--env is required" in capsys.readouterr().err
