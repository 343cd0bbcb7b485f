"""End-to-end smoke runs, determinism, resume equivalence, bad input and non-finite losses."""

import dataclasses
import json

import pytest
import torch
from trainopts import TINY, kill_after, kill_in_bc_epoch

from mixture.algorithms import list_algorithms
from mixture.cli import main
from mixture.errors import InputError
from mixture.training.config import DIFFICULTIES, make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import NonFiniteLossError, Trainer

TIMING = ("env_steps_per_s",)


def _metrics(run):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in read_metrics(run / "metrics.csv")]


@pytest.mark.parametrize("algo", list_algorithms())
def test_every_algorithm_trains_end_to_end(algo, tmp_path):
    cfg = make_config("pcp-5x5", algo, seed=1, **TINY)
    summary = Trainer(cfg, tmp_path / "run").run()
    assert summary["iterations"] == 2
    for key in ("episode_len_mean", "episode_len_std", "success_rate", "frames", "env_steps_per_s"):
        assert key in summary
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["episode_len_mean"] == summary["episode_len_mean"]
    assert (tmp_path / "run" / "checkpoints" / "best.pt").exists()
    assert (tmp_path / "run" / "config.json").exists()
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    # the summary reports the last evaluation, and the best one over the run
    assert summary["episode_len_mean"] == pytest.approx(rows[-1]["episode_len_mean"])
    assert summary["best_episode_len_mean"] == pytest.approx(min(r["episode_len_mean"] for r in rows))


def test_same_seed_same_metrics(tmp_path):
    cfg = make_config("fc-5x5", "mixture", seed=3, **TINY)
    Trainer(cfg, tmp_path / "a").run()
    Trainer(cfg, tmp_path / "b").run()
    assert _metrics(tmp_path / "a") == _metrics(tmp_path / "b")
    other = make_config("fc-5x5", "mixture", seed=4, **TINY)
    Trainer(other, tmp_path / "c").run()
    assert _metrics(tmp_path / "a") != _metrics(tmp_path / "c")


def test_a_fresh_run_over_an_old_run_dir_keeps_none_of_its_rows(tmp_path):
    """Without --resume, a run into a directory that holds an earlier run starts its metrics.csv again:
    the same rows as a run into an empty directory, iteration 0 once."""
    cfg = make_config("fc-5x5", "mixture", seed=3, **TINY)
    Trainer(cfg, tmp_path / "a").run()
    Trainer(cfg, tmp_path / "b").run()
    Trainer(cfg, tmp_path / "b").run()
    assert [r["iteration"] for r in read_metrics(tmp_path / "b" / "metrics.csv")] == [0, 1, 2]
    assert _metrics(tmp_path / "b") == _metrics(tmp_path / "a")


@pytest.mark.parametrize("flags", [{}, {"comm_memory": True}])
def test_resume_after_a_kill_matches_an_uninterrupted_run(flags, tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=5, **(TINY | {"iterations": 4} | flags))
    Trainer(cfg, tmp_path / "full").run()

    killed = Trainer(cfg, tmp_path / "killed")
    kill_after(killed, monkeypatch, 2)  # killed mid-iteration 3, after iteration 2's checkpoint
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    assert [r["iteration"] for r in read_metrics(tmp_path / "killed" / "metrics.csv")] == [0, 1, 2]
    Trainer(cfg, tmp_path / "killed").run(resume=True)
    assert _metrics(tmp_path / "killed") == _metrics(tmp_path / "full")


def test_a_run_killed_during_bc_pretraining_resumes_from_its_last_epoch(tmp_path, monkeypatch):
    """BC pretraining (before iteration 1) is checkpointed after every epoch: a run killed in epoch 3 of 3
    redoes only that epoch and ends where an uninterrupted run does (metrics and weights)."""
    cfg = make_config("fc-5x5", "mixture", seed=2, bc_pretrain_epochs=3, **TINY)
    Trainer(cfg, tmp_path / "full").run()

    killed = Trainer(cfg, tmp_path / "killed")
    kill_in_bc_epoch(killed, monkeypatch, 3)
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    saved = torch.load(tmp_path / "killed" / "checkpoints" / "last.pt", weights_only=False)
    assert (saved["iteration"], saved["bc_pretrain"]["epochs"]) == (0, 2)

    resumed = Trainer(cfg, tmp_path / "killed")
    epochs = []
    original_resumed = resumed._bc_epoch
    monkeypatch.setattr(resumed, "_bc_epoch", lambda: epochs.append(1) or original_resumed())
    resumed.run(resume=True)
    assert len(epochs) == 1  # only the epoch the kill interrupted
    assert _metrics(tmp_path / "killed") == _metrics(tmp_path / "full")
    # the last pretraining epoch's loss, logged once under its own name (row 1's loss_bc is the online term's)
    row = _metrics(tmp_path / "killed")[1]
    pretrained = torch.load(tmp_path / "full" / "checkpoints" / "last.pt", weights_only=False)["bc_pretrain"]
    assert row["pretrain_loss_bc"] == pytest.approx(pretrained["stats"]["loss_bc"], rel=1e-6)
    assert row["pretrain_loss_bc"] != pytest.approx(row["loss_bc"])
    full = torch.load(tmp_path / "full" / "checkpoints" / "last.pt", weights_only=False)["loss"]
    again = torch.load(tmp_path / "killed" / "checkpoints" / "last.pt", weights_only=False)["loss"]
    for name, value in full.items():
        torch.testing.assert_close(again[name], value, rtol=0, atol=0)


def test_comm_memory_state_is_carried_by_the_collector(tmp_path):
    """The channel's memory ``(g, "comm_rhs")`` reaches the collector (its primer) and each step reads the
    state the previous step wrote: without the primer it would restart from zero at every step."""
    tr = Trainer(make_config("fc-5x5", "mixture", seed=0, comm_memory=True, **TINY), tmp_path / "run")
    data = tr.collector.rollout()  # [envs, T]
    for g in tr.env_cfg.teams:
        stored, written = data[g, "comm_rhs"], data["next", g, "comm_rhs"]
        assert stored[:, 1:].abs().sum() > 0
        cont = ~data["is_init"][:, 1:, 0]  # steps that continue the previous one
        torch.testing.assert_close(stored[:, 1:][cont], written[:, :-1][cont])


def test_resume_refuses_another_config_but_not_other_threads(tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=5, **(TINY | {"iterations": 3}))
    killed = Trainer(cfg, tmp_path / "run")
    kill_after(killed, monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    with pytest.raises(InputError, match=r"different config \(\['lr'\]\)"):
        Trainer(dataclasses.replace(cfg, lr=cfg.lr * 2), tmp_path / "run").run(resume=True)
    # a refused resume leaves config.json describing the checkpoint (mixture eval rebuilds from it)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["lr"] == cfg.lr
    logged = []
    Trainer(dataclasses.replace(cfg, threads=2), tmp_path / "run", log=logged.append).run(resume=True)
    assert [r["iteration"] for r in read_metrics(tmp_path / "run" / "metrics.csv")] == [0, 1, 2, 3]
    assert any("resuming with 2 torch thread(s); the checkpoint was written with 1" in m for m in logged)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["threads"] == 2


def _weights(run):
    state = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    return {k: v for k, v in state["loss"].items() if v.is_floating_point()}


@pytest.mark.parametrize("algo, budget", [("mixture", "iterations"), ("mixture", "frames"),
                                          ("bc-dc", "iterations")])
def test_resume_with_a_longer_budget_matches_a_run_started_with_it(algo, budget, tmp_path):
    """A finished run resumed with a larger --iterations / --frames ends where a run started with that
    budget ends: the same metrics row for row and the same last weights."""
    def cfg_for(n):
        given = {"iterations": n} if budget == "iterations" else {"frames": n * TINY["frames_per_batch"]}
        return make_config("fc-5x5", algo, seed=6, **(TINY | given))

    Trainer(cfg_for(3), tmp_path / "long").run()
    assert Trainer(cfg_for(2), tmp_path / "short").run()["iterations"] == 2
    logged = []
    summary = Trainer(cfg_for(3), tmp_path / "short", log=logged.append).run(resume=True)
    assert summary["iterations"] == 3
    assert any("budget of 3 iterations; the checkpoint was written for 2 (at iteration 2)" in m
               for m in logged)
    assert _metrics(tmp_path / "short") == _metrics(tmp_path / "long")
    short, long = _weights(tmp_path / "short"), _weights(tmp_path / "long")
    assert short.keys() == long.keys()
    assert all(torch.equal(short[k], long[k]) for k in long)
    assert json.loads((tmp_path / "short" / "config.json").read_text())[budget] == getattr(cfg_for(3), budget)


def test_resume_with_a_longer_budget_for_a_seed_group(tmp_path):
    cfg = make_config("fc-5x5", "mixture", seed=0, **TINY)
    Trainer(dataclasses.replace(cfg, iterations=3), tmp_path / "long", seeds=[0, 1]).run()
    Trainer(cfg, tmp_path / "short", seeds=[0, 1]).run()
    Trainer(dataclasses.replace(cfg, iterations=3), tmp_path / "short", seeds=[0, 1]).run(resume=True)
    for k in (0, 1):
        assert _metrics(tmp_path / "short" / f"seed_{k}") == _metrics(tmp_path / "long" / f"seed_{k}")


def test_resume_refuses_a_budget_that_ends_before_the_checkpoint(tmp_path):
    cfg = make_config("fc-5x5", "mixture", seed=5, **TINY)
    Trainer(cfg, tmp_path / "run").run()
    with pytest.raises(InputError, match=r"checkpoint is at iteration 2, past the budget of 1 iterations"):
        Trainer(dataclasses.replace(cfg, iterations=1), tmp_path / "run").run(resume=True)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["iterations"] == 2


def test_non_finite_loss_stops_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=0, **(TINY | {"iterations": 3}))
    tr = Trainer(cfg, tmp_path / "run")
    real = tr.loss.forward
    calls = {"n": 0}

    def poisoned(td, expert=None):
        out = real(td, expert=expert)
        calls["n"] += 1
        if tr.iteration >= 1:
            out["loss_objective"] = out["loss_objective"] * float("nan")
        return out

    monkeypatch.setattr(tr.loss, "forward", poisoned)
    with pytest.raises(NonFiniteLossError, match="non-finite loss_objective at iteration 2"):
        tr.run()
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=False)
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())


@pytest.mark.parametrize("argv, match", [
    (["train", "--env", "fc-5x5", "--algo", "gail"], "unknown algorithm 'gail'; allowed: mixture"),
    (["train", "--env", "fc-9x9"], "unknown preset 'fc-9x9'"),
    (["train", "--env", "fc-5x5", "--lr", "-1"], "lr must be a non-negative number"),
    (["train", "--env", "fc-5x5", "--num-envs", "0"], "num_envs must be a positive integer"),
    (["train", "--env", "fc-5x5", "--ppo-epochs", "0"], "ppo_epochs must be a positive integer"),
    # 128 frames = 16 segments of 8 < fc-10x10's 32-segment minibatch: no PPO step would ever run
    (["train", "--env", "fc-10x10", "--num-envs", "8", "--frames-per-batch", "128"],
     "segments_per_minibatch (32) is more than the 16 segments of a batch"),
    (["train", "--env", "fc-5x5", "--num-envs", "8", "--frames-per-batch", "64", "--segments-per-minibatch",
      "4"], "discriminator_batch (128) is more than frames_per_batch (64)"),
    (["train", "--env", "fc-5x5", "--algo", "bc-dc", "--frames", "100000"],
     "bc-dc trains on the demonstrations only (no env frames): its budget is --iterations"),
])
def test_cli_config_errors_name_the_field(argv, match, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    assert match in capsys.readouterr().err


def test_a_dataset_for_another_preset_is_refused(tmp_path, capsys):
    from mixture.data import generate_demos, save_demos

    save_demos(generate_demos("pp-5x5", 100, seed=0), tmp_path / "pp")
    argv = ["train", "--env", "pcp-5x5", "--demos", str(tmp_path / "pp"), "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "preset" in err and "pp-5x5" in err and "pcp-5x5" in err


def test_cli_train_eval_plot(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--env", "pp-5x5", "--iterations", "1", "--num-envs", "8", "--frames-per-batch", "128",
            "--segments-per-minibatch", "4", "--ppo-epochs", "2", "--eval-episodes", "4", "--demo-timesteps",
            "300", "--out", str(run), "--no-progress", "--plot", str(tmp_path / "curve.png")]
    assert main(argv) == 0
    assert json.loads((run / "config.json").read_text())["ppo_epochs"] == 2
    out = capsys.readouterr().out
    assert "learned episode_len=" in out and "expert episode_len=" in out
    assert (tmp_path / "curve.png").stat().st_size > 1000
    assert main(argv) == 2  # the run exists: refuse to overwrite without --resume
    assert main(["eval", str(run), "--episodes", "5"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["episodes"] == 5
    # the same evaluation by hand: the best checkpoint's policy on 5 envs seeded as `mixture eval` does
    from mixture.training.evaluation import evaluate, make_policy_env
    from mixture.training.trainer import load_run

    _, policy, _ = load_run(run, "best")
    torch.manual_seed(12345)
    env = make_policy_env("pp-5x5", 5, 12345, [policy.make_tensordict_primer()])
    assert result["episode_len_mean"] == pytest.approx(evaluate(policy, env)["episode_len_mean"])
    assert main(["eval", str(run), str(run), "--episodes", "5"]) == 2  # one run twice is not two seeds
    assert "is given twice" in capsys.readouterr().err
    import shutil

    shutil.copytree(run, tmp_path / "copy")  # two directories holding the same run: pooled as two
    assert main(["eval", str(run), str(tmp_path / "copy"), "--episodes", "5"]) == 0
    agg = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert agg["runs"] == 2 and agg["episode_len_iqm"] == result["episode_len_mean"]
    assert agg["ci95"][0] <= agg["episode_len_iqm"] <= agg["ci95"][1]
    assert main(["plot", str(run), "--out", str(tmp_path / "p.png")]) == 0


@pytest.mark.parametrize("extra", [[], ["--mim-coef", "0", "--bc-coef", "0"]])
def test_example_script_runs(tmp_path, extra):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "examples" / "train_fc.py"
    out = subprocess.run([sys.executable, str(script), "--iterations", "1", "--num-envs", "8",
                          "--frames-per-batch", "128", "--segments-per-minibatch", "4",
                          "--demo-timesteps", "500", *extra],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "iteration    1" in out.stdout and "steps-to-finish" in out.stdout


def test_a_damaged_cached_dataset_is_regenerated(tmp_path, monkeypatch):
    from mixture.data import load_demos
    from mixture.training.trainer import obtain_demos

    monkeypatch.setenv("MIXTURE_CACHE", str(tmp_path / "cache"))
    cfg = make_config("pp-5x5", "mixture", demo_timesteps=200)
    first = obtain_demos(cfg, {}, log=lambda *_: None).clone()  # memory-mapped: copy before damaging
    (path,) = list((tmp_path / "cache" / "demos").iterdir())
    data_files = sorted(p for p in (path / "data").rglob("*.memmap"))
    data_files[0].write_bytes(b"garbage")
    messages = []
    again = obtain_demos(cfg, {}, log=messages.append)
    assert any("unusable" in m for m in messages)
    assert (again == first).all()
    load_demos(path)  # the cache is whole again



def test_a_dataset_cached_by_other_expert_code_is_not_reused(tmp_path, monkeypatch):
    """The cache is keyed by mixture.experts.DEMO_VERSION: after a change that alters the demonstrations
    (and bumps it) the set is generated again instead of silently reused."""
    from mixture.training import trainer as trainer_mod

    monkeypatch.setenv("MIXTURE_CACHE", str(tmp_path / "cache"))
    cfg = make_config("pp-5x5", "mixture", demo_timesteps=200)
    logs = []
    trainer_mod.obtain_demos(cfg, {}, log=logs.append)
    trainer_mod.obtain_demos(cfg, {}, log=logs.append)
    assert sum("generating" in m for m in logs) == 1  # the second call reads the cache
    monkeypatch.setattr(trainer_mod, "DEMO_VERSION", trainer_mod.DEMO_VERSION + 1)
    trainer_mod.obtain_demos(cfg, {}, log=logs.append)
    assert sum("generating" in m for m in logs) == 2
    assert len(list((tmp_path / "cache" / "demos").iterdir())) == 2

def _override_value(name):
    default = getattr(make_config("fc-5x5", "mixture"), name)
    if name == "frames_per_batch":
        return 2 * 4096
    if name == "num_envs":
        return 32
    if name == "segment_len":  # must divide frames_per_batch / num_envs = 64
        return 16
    if isinstance(default, float):
        return default * 0.5 + 1e-4
    return (default or 2) + 2


def test_every_train_override_flag_reaches_the_config():
    """Each override flag of ``mixture train`` lands in the TrainConfig (a flag missing from the forwarding
    list once silently trained with the default)."""
    from mixture.cli import build_parser
    from mixture.cli.train import OVERRIDES, config_from_args

    assert {"lr", "ppo_epochs", "segments_per_minibatch"} <= set(OVERRIDES)
    for name in OVERRIDES:
        value = _override_value(name)
        flag = f"--{name.replace('_', '-')}"
        args = build_parser().parse_args(["train", "--env", "fc-5x5", flag, str(value)])
        cfg, _ = config_from_args(args)
        assert getattr(cfg, name) == pytest.approx(value), name


def test_fast_profile_config_and_explicit_flags_win():
    from mixture.cli import build_parser
    from mixture.cli.train import (
        FAST_LR_FACTOR,
        FAST_MINIBATCH_FACTOR,
        FAST_PPO_EPOCHS,
        FAST_PROFILE,
        config_from_args,
    )

    base = make_config("fc-5x5", "mixture")
    cfg, _ = config_from_args(build_parser().parse_args(["train", "--env", "fc-5x5", "--fast"]))
    for name, value in FAST_PROFILE.items():
        assert getattr(cfg, name) == value, name
    assert cfg.ppo_epochs == FAST_PPO_EPOCHS["easy"]
    assert cfg.segments_per_minibatch == FAST_MINIBATCH_FACTOR["easy"] * base.segments_per_minibatch
    assert cfg.lr == pytest.approx(FAST_LR_FACTOR * base.lr)
    assert cfg.frames == base.iterations * base.frames_per_batch  # the paper's frame budget, bigger batches
    for env in ("fc-10x10", "pp-20x20", "fc-human-easy"):  # medium, hard, human: their difficulty's factor
        other = make_config(env, "mixture")
        cfg, _ = config_from_args(build_parser().parse_args(["train", "--env", env, "--fast"]))
        factor = FAST_MINIBATCH_FACTOR[other.difficulty]
        assert cfg.segments_per_minibatch == factor * other.segments_per_minibatch, env
        assert cfg.ppo_epochs == FAST_PPO_EPOCHS[other.difficulty], env
    assert set(FAST_MINIBATCH_FACTOR) == set(FAST_PPO_EPOCHS) == set(DIFFICULTIES)
    argv = ["train", "--env", "fc-5x5", "--fast", "--ppo-epochs", "3", "--lr", "0.002", "--threads", "1"]
    cfg, _ = config_from_args(build_parser().parse_args(argv))
    assert (cfg.ppo_epochs, cfg.lr, cfg.threads) == (3, 0.002, 1)


def test_max_grad_norm_flag_takes_a_number_or_none(capsys):
    """``--max-grad-norm none`` is the original's medium / hard behaviour (no clipping,
    docs/original.md#gradient-clipping)."""
    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args

    def parse(*extra):
        return config_from_args(build_parser().parse_args(["train", "--env", "fc-10x10", *extra]))[0]

    assert parse().max_grad_norm == 5.0
    assert parse("--max-grad-norm", "1.5").max_grad_norm == 1.5
    assert parse("--max-grad-norm", "none").max_grad_norm is None
    assert parse("--fast", "--max-grad-norm", "None").max_grad_norm is None
    for bad in ("0", "-1", "nan", "inf", "big"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["train", "--env", "fc-10x10", "--max-grad-norm", bad])
        assert "--max-grad-norm: must be a positive number or 'none'" in capsys.readouterr().err


def test_env_override_flag_parses_and_is_validated(capsys):
    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args

    def parse(*extra):
        return config_from_args(build_parser().parse_args(["train", "--env", "fc-10x10", *extra]))[0]

    assert parse().env_overrides == {}
    cfg = parse("--env-override", "own_cell_fire=true", "--env-override", "max_steps=100")
    assert cfg.env_overrides == {"own_cell_fire": True, "max_steps": 100}
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--env", "fc-10x10", "--env-override", "max_steps"])
    assert "expected KEY=VALUE" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown override 'n_fire'.*n_fires"):
        parse("--env-override", "n_fire=2")
    with pytest.raises(ValueError, match="'own_cell_fire' applies only to the fc-"):
        config_from_args(build_parser().parse_args(["train", "--env", "pp-5x5", "--env-override",
                                                    "own_cell_fire=true"]))


def test_training_without_gradient_clipping_runs(tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=0, **TINY)
    cfg = dataclasses.replace(cfg, max_grad_norm=None)
    tr = Trainer(cfg, tmp_path / "run")
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", lambda *a, **k: pytest.fail("clipped"))
    summary = tr.run()
    assert summary["iterations"] == 2
    rows = read_metrics(tmp_path / "run" / "metrics.csv")[1:]
    assert all(r["grad_norm"] > 0 for r in rows)  # still logged


def test_cli_shows_bad_input_as_one_line_and_bugs_with_a_traceback(tmp_path, capsys, monkeypatch):
    from mixture.errors import InputError

    assert main(["train", "--env", "fc-5x5", "--lr", "-1", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lr must be a non-negative number" in err

    def internal_bug(self, resume=False):
        raise ValueError("an internal ValueError")

    monkeypatch.setattr(Trainer, "run", internal_bug)
    with pytest.raises(ValueError, match="an internal ValueError") as info:
        main(["train", "--env", "fc-5x5", "--out", str(tmp_path / "b"), "--no-progress",
              "--demo-timesteps", "300", "--num-envs", "8", "--eval-episodes", "4"])
    assert not isinstance(info.value, InputError)


def test_bc_segment_len_clones_whole_episodes(tmp_path):
    """``bc_segment_len`` >= the longest demo episode: one BC segment per episode, each from its episode's
    start (where the zero GRU state is the true one); the default cuts 8-step segments, most of them
    mid-episode."""
    from mixture.data.segments import MASK_KEY

    tr = Trainer(make_config("fc-5x5", "bc-dc", seed=0, **(TINY | {"bc_segment_len": 80})), tmp_path / "a")
    demos, segs = tr.demos, tr.demo_segments
    episodes = int(demos["is_init"].sum())  # the demo set holds whole episodes, each starting with is_init
    assert segs.shape == (episodes, 80)
    assert segs["is_init"][:, 0].all() and not segs["is_init"][:, 1:].any()
    assert int(segs[MASK_KEY].sum()) == demos.shape[0]  # every demo step once, nothing else
    default = Trainer(make_config("fc-5x5", "bc-dc", seed=0, **TINY), tmp_path / "b").demo_segments
    assert default.shape[1] == 8 and default.shape[0] > episodes and not default["is_init"][:, 0].all()
    assert tr.run()["iterations"] == 2


def test_own_fire_coef_labels_the_env_and_demos_and_trains_the_head(tmp_path):
    """``--own-fire-coef`` (not the paper's): the env and the generated demos carry the label, the
    policy's observation does not; the term is logged, in BC pretraining too, and its head is trained."""
    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args
    from mixture.data.demos import DatasetError

    cfg = make_config("fc-5x5", "mixture", seed=0, **(TINY | {"own_fire_coef": 1.0, "bc_pretrain_epochs": 1}))
    tr = Trainer(cfg, tmp_path / "a")
    assert tr.env_cfg.own_cell_fire_label and not tr.env_cfg.own_cell_fire
    assert tr.env_cfg.obs_dim("action") == 2
    assert ("action", "own_cell_fire") in tr.demos.keys(True)
    head = tr.loss.own_fire.head.weight.detach().clone()
    tr.run()
    rows = read_metrics(tmp_path / "a" / "metrics.csv")[1:]
    assert all(r["loss_own_fire"] > 0 and 0 <= r["own_fire_accuracy"] <= 1 for r in rows)
    assert "bc_loss_own_fire" in rows[0]
    assert not torch.equal(head, tr.loss.own_fire.head.weight)
    # off by default: no label, no term, no head
    plain = Trainer(make_config("fc-5x5", "mixture", seed=0, **TINY), tmp_path / "b")
    assert plain.loss.own_fire is None and not plain.env_cfg.own_cell_fire_label
    # refused where it cannot apply, or without labelled demos
    with pytest.raises(ValueError, match="own_fire_coef > 0 .* FireCommander"):
        config_from_args(build_parser().parse_args(["train", "--env", "pp-5x5", "--own-fire-coef", "1"]))
    unlabelled = dataclasses.replace(cfg, own_fire_coef=0.0)
    demos = Trainer(unlabelled, tmp_path / "c").demos
    with pytest.raises(DatasetError, match=r"\('action', 'own_cell_fire'\) .* has none"):
        Trainer(cfg, tmp_path / "d", demos=demos)


def test_a_solo_checkpoint_writes_best_before_what_resume_reads(tmp_path, monkeypatch):
    """``last.pt`` (what --resume reads, recording the new best) is written after ``best.pt``: a run killed
    between the two used to resume past an improving iteration whose weights best.pt never got."""
    import mixture.training.trainer as trainer_mod

    cfg = make_config("pp-5x5", "mixture", seed=0, **TINY)
    tr = Trainer(cfg, tmp_path)
    written = []
    monkeypatch.setattr(trainer_mod, "atomic_save", lambda obj, path: written.append(path.name))
    tr.save_checkpoint(best=True)
    assert written == ["best.pt", "last.pt"]
