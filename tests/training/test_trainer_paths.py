"""Trainer paths the end-to-end runs do not pin down: PPO's ratio before the first update on the trainer's
own segment cut, offline BC pretraining, a discriminator that learns to tell expert from policy, the
non-finite-gradient guard, the optimisers' settings and demo sets without metadata."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from trainopts import TINY, kill_after, rollout_segments

from mixture.data import DatasetError, generate_demos
from mixture.data.segments import split_segments
from mixture.objectives import BCLoss
from mixture.training.config import make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import NonFiniteLossError, Trainer


@pytest.mark.parametrize("env, algo", [("fc-5x5", "mixture"), ("pcp-5x5", "ma-gail"),
                                       ("pp-10x10", "mixture")])
def test_ratio_is_one_before_the_first_update(env, algo, tmp_path):
    """Re-running the policy over the stored segments (hidden state at each segment start, is_init inside)
    reproduces the collector's log-probs exactly: no clipped step, zero KL."""
    cfg = make_config(env, algo, seed=0, **(TINY | {"frames_per_batch": 256, "width": 16}))
    tr = Trainer(cfg, tmp_path / "run")
    segs = rollout_segments(tr)
    with torch.no_grad():
        out = tr.loss(segs, expert=None)
    assert out["clip_fraction"].item() == 0.0
    assert abs(out["kl_approx"].item()) < 1e-6


@pytest.mark.parametrize("bc", ["offline", "online"])
def test_bc_pretraining_runs_once_and_lowers_the_demo_nll(tmp_path, monkeypatch, bc):
    """``--bc offline`` pretrains and then runs PPO alone; ``--bc online --bc-pretrain-epochs N``
    pretrains and keeps the online BC term."""
    cfg = make_config("pp-5x5", "mixture", seed=0, **(TINY | {"iterations": 2}), bc=bc,
                      bc_pretrain_epochs=3)
    tr = Trainer(cfg, tmp_path / "run")
    calls = []
    real = tr._bc_epoch
    monkeypatch.setattr(tr, "_bc_epoch", lambda: calls.append(tr.iteration) or real())
    nll = BCLoss(tr.policy)
    demo_segs = split_segments(tr.demos, cfg.segment_len)
    with torch.no_grad():
        before = nll(demo_segs)["loss_bc"].item()
    tr.train_iteration()
    with torch.no_grad():
        after_pretraining = nll(demo_segs)["loss_bc"].item()
    tr.iteration += 1
    row = tr.train_iteration()[0]
    assert calls == [0, 0, 0]  # three epochs before the first PPO iteration, none afterwards
    assert after_pretraining < before - 0.1
    assert ("loss_bc" in row) == (bc == "online")  # the PPO iteration's own BC term


def test_the_pretrained_policy_is_evaluated_before_ppo_and_kept_across_a_resume(tmp_path, monkeypatch):
    """The first iteration's row and summary.json carry ``pretrain_episode_len_mean`` / ``_success_rate``:
    the policy after its BC epochs and before any PPO update, on iteration 0's evaluation episodes
    (expected value: a second trainer's ten BC epochs by hand, then its evaluation)."""
    cfg = make_config("pcp-5x5", "mixture", seed=0, **(TINY | {"iterations": 3}), bc="offline",
                      bc_pretrain_epochs=10)
    by_hand = Trainer(cfg, tmp_path / "by_hand")
    untrained = by_hand.evaluate_seeds()[0]
    for _ in range(10):
        by_hand._bc_epoch()
    expected = by_hand.evaluate_seeds()[0]
    assert expected["episode_len_mean"] < untrained["episode_len_mean"]  # pretraining shows in this case

    killed = Trainer(cfg, tmp_path / "run")
    kill_after(killed, monkeypatch, 2)  # dies in iteration 3, after iteration 2's checkpoint
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    assert rows[1]["iteration"] == 1
    for key in ("episode_len_mean", "success_rate"):
        assert rows[1][f"pretrain_{key}"] == pytest.approx(expected[key], abs=1e-9)
        assert all(f"pretrain_{key}" not in r for r in rows[2:])  # logged once, in the first PPO iteration
    summary = Trainer(cfg, tmp_path / "run").run(resume=True)  # restored from the checkpoint, not re-run
    assert summary["pretrain_episode_len_mean"] == pytest.approx(expected["episode_len_mean"], abs=1e-9)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["pretrain_success_rate"] == (
        pytest.approx(expected["success_rate"], abs=1e-9))


def test_bc_pretraining_defaults_and_refusals():
    assert make_config("pp-5x5", "mixture", bc="offline").bc_pretrain_epochs == 50
    assert make_config("pp-5x5", "mixture", bc="online").bc_pretrain_epochs == 0
    assert make_config("pp-5x5", "bc-dc").bc_pretrain_epochs == 0  # BC epochs are its whole training
    with pytest.raises(ValueError, match="bc_pretrain_epochs > 0 pretrains the policy by BC before PPO"):
        make_config("pp-5x5", "mixture", bc="none", bc_pretrain_epochs=5)
    with pytest.raises(ValueError, match="bc_pretrain_epochs must be a non-negative integer"):
        make_config("pp-5x5", "mixture", bc_pretrain_epochs=-1)


def test_a_trained_discriminator_rewards_expert_transitions_above_the_policys(tmp_path):
    cfg = make_config("pp-5x5", "nc-ma-gail", seed=0, **(TINY | {"frames_per_batch": 1024,
                                                                  "demo_timesteps": 2000}))
    tr = Trainer(cfg, tmp_path / "run")
    batches = [tr.collector.rollout() for _ in range(2)]
    for k in range(20):  # 160 discriminator steps; the policy stays the random initial one
        tr._update_discriminator(batches[k % 2].unsqueeze(0))  # [S=1, E, T]
    fresh = tr.collector.rollout()  # held out
    expert = tr.demo_flat[torch.randperm(tr.demo_flat.shape[0])[:512]].clone()
    with torch.no_grad():
        r_pol = tr.reward(fresh.clone())["next", "predator", "reward"].mean().item()
        r_exp = tr.reward(expert)["next", "predator", "reward"].mean().item()
    # rewards are log D: expert transitions near log 1 = 0, the policy's far below
    assert r_exp > r_pol + 0.5


def test_a_non_finite_gradient_stops_the_run_before_any_weight_is_written(tmp_path):
    """A finite loss with a NaN gradient must not reach the weights nor last.pt."""
    cfg = make_config("fc-5x5", "mixture", seed=0, **(TINY | {"iterations": 3}))
    tr = Trainer(cfg, tmp_path / "run")
    weight = next(p for n, p in tr.loss.named_parameters() if "heads" in n)
    weight.register_hook(lambda g: g * float("nan") if tr.iteration >= 1 else g)
    with pytest.raises(NonFiniteLossError, match="non-finite gradient norm at iteration 2"):
        tr.run()
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=False)
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())
    assert all(torch.isfinite(p).all() for p in tr.loss.parameters())


def test_a_non_finite_discriminator_weight_is_never_checkpointed(tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=0, **(TINY | {"iterations": 3}))
    tr = Trainer(cfg, tmp_path / "run")
    real = tr._update_discriminator

    def poisons(data):
        out = real(data)
        if tr.iteration >= 1:
            with torch.no_grad():
                next(tr.disc.parameters()).fill_(float("inf"))
        return out

    monkeypatch.setattr(tr, "_update_discriminator", poisons)
    with pytest.raises(NonFiniteLossError, match="non-finite weights .*disc"):
        tr.run()
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=False)
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())


def test_optimisers_follow_the_config(tmp_path):
    cfg = make_config("fc-5x5", "mixture", seed=0, **TINY, lr=2e-4, discriminator_lr=3e-5)
    tr = Trainer(cfg, tmp_path / "run")
    assert tr.optim.param_groups[0]["lr"] == 2e-4 and tr.optim.param_groups[0]["weight_decay"] == 0.0
    assert tr.disc_optim.param_groups[0]["lr"] == 3e-5
    assert {id(p) for p in tr.disc_optim.param_groups[0]["params"]} == {id(p) for p in tr.disc.parameters()}
    human = make_config("fc-human-easy", "mixture", weight_decay=0.0)
    assert human.weight_decay == 0.0  # an explicit 0 is kept (the human default is 1e-5)
    assert make_config("fc-human-easy", "mixture").weight_decay == 1e-5
    assert make_config("fc-5x5", "mixture", max_grad_norm=None).max_grad_norm is None
    assert make_config("pcp-10x10", "bc-dc").lr == 1e-3  # BC+DC: the original's policy lr


def test_a_demo_set_without_metadata_is_still_checked(tmp_path):
    demos = generate_demos("pp-5x5", 200, seed=0).clone()  # clone(): the metadata is gone
    cfg = make_config("pp-5x5", "mixture", seed=0, **TINY)
    Trainer(cfg, tmp_path / "ok", demos=demos)  # fits
    bad = demos.clone()
    bad["predator", "action"][0] = 99
    with pytest.raises(DatasetError, match=r"predator/action: integers in \[0, 5\)"):
        Trainer(cfg, tmp_path / "bad", demos=bad)
    other = generate_demos("pp-10x10", 200, seed=0).clone()
    with pytest.raises(DatasetError, match="predator/observation"):
        Trainer(cfg, tmp_path / "other", demos=other)


def test_config_none_overrides_are_literal():
    base = make_config("fc-5x5", "mixture")
    assert dataclasses.replace(base, max_grad_norm=None) == make_config("fc-5x5", "mixture",
                                                                         max_grad_norm=None)
    assert make_config("fc-5x5", "mixture", lr=None).lr == base.lr  # None fields are still filled


@pytest.mark.parametrize("seeds", [[0], [0, 1]])
def test_critic_warmup_trains_only_the_critic_and_the_discriminator(tmp_path, seeds):
    """``critic_warmup_iterations=1``: iteration 1 leaves every policy / MIM weight of every seed exactly as
    initialised (and its PPO ratio at 1: ``kl_approx`` 0) while the critic and discriminator learn;
    iteration 2 moves the policy."""
    cfg = make_config("fc-5x5", "mixture", seed=0, **TINY, critic_warmup_iterations=1, mim_coef=0.1)
    tr = Trainer(cfg, tmp_path / "run", seeds=seeds)

    def weights():
        return [{name: v.clone() for name, v in tr.member_state_dict(k)["loss"].items()
                 if v.is_floating_point()} for k in range(len(seeds))]

    def moved(before, after, prefix):
        names = [n for n in before if n.startswith(prefix)]
        assert names, prefix
        return [n for n in names if not torch.equal(before[n], after[n])]

    start = weights()
    rows = tr.train_iteration()
    tr.iteration += 1
    warm = weights()
    for k in range(len(seeds)):
        assert moved(start[k], warm[k], "policy.") == []
        assert moved(start[k], warm[k], "mim.decoder.") == []
        assert moved(start[k], warm[k], "critic.")
        assert moved(start[k], warm[k], "disc.")
        assert rows[k]["kl_approx"] == pytest.approx(0.0, abs=1e-7)
        assert rows[k]["loss_critic"] > 0
    tr.train_iteration()
    after = weights()
    for k in range(len(seeds)):
        assert moved(warm[k], after[k], "policy.")


def test_critic_warmup_refusals():
    with pytest.raises(ValueError, match="critic_warmup_iterations must be a non-negative integer"):
        make_config("pp-5x5", "mixture", critic_warmup_iterations=-1)
    with pytest.raises(ValueError, match="critic_warmup_iterations > 0 freezes the policy"):
        make_config("pp-5x5", "bc-dc", critic_warmup_iterations=2)
    with pytest.raises(ValueError, match="it needs critic_coef > 0"):
        make_config("pp-5x5", "mixture", critic_warmup_iterations=2, critic_coef=0.0)
