"""Seeds trained together (``Trainer(cfg, out, seeds=[...])``, ``mixture train --seeds``): each seed of a
group is its solo run, computed in one vmapped update; the group's files, resume and non-finite guard."""

from __future__ import annotations

import json

import pytest
import torch
from torchrl.objectives.value.functional import generalized_advantage_estimate
from trainopts import TINY, kill_after, kill_in_bc_epoch

from mixture.algorithms import list_algorithms
from mixture.cli import main
from mixture.envs import make
from mixture.errors import InputError
from mixture.objectives.ppo import _gae_out_of_place
from mixture.training.config import make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import NonFiniteLossError, Trainer

SMALL = TINY | {"width": 16}
#: Columns that are measurements of time, not results.
TIMING = ("env_steps_per_s",)
#: A group's update is one vmapped call (bmm instead of mm, attention written out instead of SDPA): the same
#: math in another summation order, so its losses agree with the solo run's to float32 rounding, amplified
#: a little by two iterations of Adam.
RTOL = 1e-4


def _rows(run):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in read_metrics(run / "metrics.csv")]


def _assert_close_rows(group_rows, solo_rows, rtol):
    assert len(group_rows) == len(solo_rows)
    for g, s in zip(group_rows, solo_rows):
        assert g.keys() == s.keys()
        for key in s:
            assert g[key] == pytest.approx(s[key], rel=rtol, abs=1e-6), key


def test_each_seed_of_a_group_is_its_solo_run(tmp_path):
    """Seeds 0-2 trained together give, seed by seed, the losses, rewards and evaluations of the three solo
    runs (within float32 rounding); the seeds differ from each other (no shared randomness)."""
    cfg = make_config("fc-5x5", "mixture", seed=0, **SMALL)
    Trainer(cfg, tmp_path / "group", seeds=[0, 1, 2]).run()
    for s in (0, 1, 2):
        Trainer(make_config("fc-5x5", "mixture", seed=s, **SMALL), tmp_path / f"solo{s}").run()
        _assert_close_rows(_rows(tmp_path / "group" / f"seed_{s}"), _rows(tmp_path / f"solo{s}"), RTOL)
    first = [_rows(tmp_path / "group" / f"seed_{s}")[1] for s in (0, 1, 2)]
    assert len({r["loss_critic"] for r in first}) == 3 and len({r["reward_perception"] for r in first}) == 3


def test_a_group_of_one_is_the_solo_run_exactly(tmp_path):
    cfg = make_config("pcp-5x5", "mixture", seed=0, **SMALL)
    Trainer(make_config("pcp-5x5", "mixture", seed=4, **SMALL), tmp_path / "solo").run()
    Trainer(cfg, tmp_path / "one", seeds=[4]).run()  # seeds= overrides cfg.seed
    assert _rows(tmp_path / "one") == _rows(tmp_path / "solo")
    assert json.loads((tmp_path / "one" / "config.json").read_text())["seed"] == 4


@pytest.mark.parametrize("algo, flags", [
    *[(a, {}) for a in list_algorithms()],
    ("mixture", {"bc": "offline", "bc_pretrain_epochs": 1}),
    ("mixture", {"comm": "concat"}),
    ("mixture", {"comm": "none"}),
    ("mixture", {"comm_memory": True}),
    ("bc-dc", {"comm_memory": True}),
    ("mixture", {"discriminator": "decentralized", "bc": "none"}),
    ("mixture", {"discriminator": "centralized"}),
    ("mixture", {"max_grad_norm": None, "normalize_reward": False}),
])
def test_every_algorithm_and_ablation_trains_as_a_group(algo, flags, tmp_path):
    cfg = make_config("pcp-5x5", algo, seed=0, **(SMALL | flags))
    out = tmp_path / "group"
    summary = Trainer(cfg, out, seeds=[3, 7]).run()
    assert summary["seeds"] == [3, 7] and summary["iterations"] == 2
    for s in (3, 7):
        run = out / f"seed_{s}"
        for name in ("config.json", "metrics.csv", "summary.json", "checkpoints/last.pt",
                     "checkpoints/best.pt"):
            assert (run / name).exists(), name
        assert json.loads((run / "config.json").read_text())["seed"] == s
        assert [r["iteration"] for r in read_metrics(run / "metrics.csv")] == [0, 1, 2]
    saved = json.loads((out / "summary.json").read_text())
    for key in ("episode_len_mean", "success_rate"):
        values = saved[key]
        assert len(values) == 2
        lo, hi = saved[f"{key}_ci95"]
        assert lo <= saved[f"{key}_iqm"] <= hi
        assert saved[f"{key}_iqm"] == pytest.approx(sum(values) / 2)  # IQM of two values: their mean
    assert saved["frames"] == 2 * json.loads((out / "seed_3" / "summary.json").read_text())["frames"]


def test_a_killed_group_resumes_exactly(tmp_path, monkeypatch):
    cfg = make_config("fc-5x5", "mixture", seed=0, **(SMALL | {"iterations": 4}))
    Trainer(cfg, tmp_path / "full", seeds=[1, 2]).run()
    killed = Trainer(cfg, tmp_path / "killed", seeds=[1, 2])
    kill_after(killed, monkeypatch, 2)  # killed mid-iteration 3, after iteration 2's checkpoint
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    Trainer(cfg, tmp_path / "killed", seeds=[1, 2]).run(resume=True)
    for s in (1, 2):
        assert _rows(tmp_path / "killed" / f"seed_{s}") == _rows(tmp_path / "full" / f"seed_{s}")
    with pytest.raises(InputError, match="holds seeds \\[1, 2\\], not \\[1, 3\\]"):
        Trainer(cfg, tmp_path / "killed", seeds=[1, 3]).resume()
    # a seed of a group is not resumed alone (its env and collector state live in the group's checkpoint)
    with pytest.raises(InputError, match="resume the group: mixture train --seeds 1 2"):
        Trainer(make_config("fc-5x5", "mixture", seed=1, **(SMALL | {"iterations": 4})),
                tmp_path / "killed" / "seed_1").resume()


def test_a_group_killed_during_bc_pretraining_resumes_exactly(tmp_path, monkeypatch):
    """A group checkpoints each BC pretraining epoch: killed in epoch 2 of 2, it ends as the full run"""
    cfg = make_config("fc-5x5", "mixture", seed=0, bc_pretrain_epochs=2, **SMALL)
    Trainer(cfg, tmp_path / "full", seeds=[1, 2]).run()
    killed = Trainer(cfg, tmp_path / "killed", seeds=[1, 2])
    kill_in_bc_epoch(killed, monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    state = torch.load(tmp_path / "killed" / "checkpoints" / "group.pt", weights_only=False)
    assert [m["bc_pretrain"]["epochs"] for m in state["members"]] == [1, 1]
    Trainer(cfg, tmp_path / "killed", seeds=[1, 2]).run(resume=True)
    for s in (1, 2):
        assert _rows(tmp_path / "killed" / f"seed_{s}") == _rows(tmp_path / "full" / f"seed_{s}")


def test_a_non_finite_gradient_in_one_seed_names_it_and_keeps_the_last_checkpoint(tmp_path):
    cfg = make_config("fc-5x5", "mixture", seed=0, **(SMALL | {"iterations": 3}))
    tr = Trainer(cfg, tmp_path / "run", seeds=[0, 5, 9])
    weight = next(p for p in tr.params if p.dim() == 3)

    def poison_seed_5(grad):
        if tr.iteration >= 1:
            grad = grad.clone()
            grad[1] = float("nan")
        return grad

    weight.register_hook(poison_seed_5)
    with pytest.raises(NonFiniteLossError, match="seed 5: non-finite gradient norm at iteration 2"):
        tr.run()
    state = torch.load(tmp_path / "run" / "checkpoints" / "group.pt", weights_only=False)
    assert [m["iteration"] for m in state["members"]] == [1, 1, 1]
    for s in (0, 5, 9):
        member = torch.load(tmp_path / "run" / f"seed_{s}" / "checkpoints" / "last.pt", weights_only=False)
        assert member["iteration"] == 1
        assert all(torch.isfinite(v).all() for v in member["loss"].values() if v.is_floating_point())


def test_cli_trains_seeds_and_each_seed_evaluates(tmp_path, capsys):
    out = tmp_path / "g"
    argv = ["train", "--env", "pp-5x5", "--seeds", "0", "1", "--iterations", "1", "--num-envs", "8",
            "--frames-per-batch", "128", "--segments-per-minibatch", "4", "--eval-episodes", "4",
            "--demo-timesteps", "300", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "episode_len IQM=" in printed and "seed 1: episode_len=" in printed
    assert main(argv) == 2  # the group exists: --resume or another --out
    assert "pass --resume" in capsys.readouterr().err
    assert main(["eval", str(out / "seed_1"), "--episodes", "4"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 4
    assert main(["eval", str(out), "--episodes", "4"]) == 0  # the group's directory: each seed, then the IQM
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert [r["run"] for r in lines[:2]] == [str(out / "seed_0"), str(out / "seed_1")]
    assert lines[2]["runs"] == 2
    assert main(["train", "--env", "pp-5x5", "--seeds", "1", "1", "--out", str(tmp_path / "x")]) == 2
    assert "--seeds must be distinct" in capsys.readouterr().err


def test_out_of_place_gae_is_torchrls_gae():
    """The GAE a vmapped group computes (no in-place writes) is TorchRL's, value for value."""
    g = torch.Generator().manual_seed(0)
    shape = (3, 2, 17, 1)
    value, nxt, reward = (torch.randn(shape, generator=g) for _ in range(3))
    done = torch.rand(shape, generator=g) < 0.2
    terminated = done & (torch.rand(shape, generator=g) < 0.5)
    ours = _gae_out_of_place(0.99, 0.5, value, nxt, reward, done, terminated)
    ref = generalized_advantage_estimate(0.99, 0.5, value, nxt, reward, done, terminated)
    for a, b in zip(ours, ref):
        assert torch.equal(a, b)


def test_no_two_seeds_share_an_env_stream(tmp_path):
    """Seed k's training and evaluation envs play streams of their own, in a group and solo. (An env seeded
    ``s`` gives env ``i`` the stream ``s + i``: seeding seed k's envs with k itself gave seeds 0 and 1 all
    their streams but one in common, and two blocks of a group the same episodes.)"""
    group = Trainer(make_config("pp-5x5", "mixture", seed=0, **SMALL), tmp_path / "g", seeds=[0, 1, 2])
    train = group.env.base_env.rng.seeds.tolist()
    assert len(set(train)) == len(train) == 3 * SMALL["num_envs"]
    group.evaluate_seeds()
    evals = group.eval_env.base_env.rng.seeds.tolist()
    assert len(set(evals)) == len(evals) and not set(evals) & set(train)
    solo = [Trainer(make_config("pp-5x5", "mixture", seed=s, **SMALL), tmp_path / f"s{s}") for s in (0, 1)]
    streams = [t.env.base_env.rng.seeds.tolist() for t in solo]
    assert not set(streams[0]) & set(streams[1])
    n = SMALL["num_envs"]
    assert train[:n] == streams[0] and train[n : 2 * n] == streams[1]  # block k is seed k's solo envs
    for t in solo:
        t.evaluate_seeds()
    evals = [set(t.eval_env.base_env.rng.seeds.tolist()) for t in solo]
    assert not evals[0] & evals[1]


def test_block_seeding_gives_each_block_its_solo_episodes():
    env = make("fc-5x5", num_envs=6)
    env.set_block_seeds([3, 10])
    solo = [make("fc-5x5", num_envs=3, seed=s) for s in (3, 10)]
    td = env.reset()
    for k, e in enumerate(solo):
        ref = e.reset()
        for g in ("perception", "action"):
            assert torch.equal(td[g, "observation"][3 * k : 3 * k + 3], ref[g, "observation"])
    with pytest.raises(InputError, match="num_envs=6 is not divisible into 4 blocks"):
        env.set_block_seeds([0, 1, 2, 3])


def test_every_seed_at_fault_is_named_and_the_discriminator_gradient_is_checked_before_its_step(tmp_path):
    """Two of three seeds with a NaN discriminator gradient: the run stops in the discriminator's update
    (before its Adam step writes NaN weights), naming both seeds."""
    cfg = make_config("fc-5x5", "mixture", seed=0, **(SMALL | {"iterations": 3}))
    tr = Trainer(cfg, tmp_path / "run", seeds=[0, 5, 9])
    weight = next(p for p in tr.disc_params if p.dim() == 3)
    before = weight.detach().clone()

    def poison(grad):
        if tr.iteration >= 1:
            grad = grad.clone()
            grad[1:] = float("nan")
        return grad

    weight.register_hook(poison)
    with pytest.raises(NonFiniteLossError, match=r"seeds 5, 9: non-finite gradient norm at iteration 2 "
                                                 r"\(discriminator\).*another --out with a lower --lr"):
        tr.run()
    assert torch.isfinite(weight).all() and not torch.equal(weight.detach(), before)


@pytest.mark.parametrize("seeds", [[0, -1], [0, 1.7], [0, True]])
def test_every_seed_of_a_group_is_a_non_negative_integer(tmp_path, seeds):
    cfg = make_config("pp-5x5", "mixture", seed=0, **SMALL)
    with pytest.raises(InputError, match="seeds must be non-negative integers"):
        Trainer(cfg, tmp_path / "run", seeds=seeds)


def test_the_python_api_refuses_a_group_over_a_solo_run_and_the_reverse(tmp_path):
    cfg = make_config("pp-5x5", "mixture", seed=0, **(SMALL | {"iterations": 1}))
    Trainer(cfg, tmp_path / "solo").run()
    with pytest.raises(InputError, match="holds a solo run"):
        Trainer(cfg, tmp_path / "solo", seeds=[0, 1]).run(resume=True)
    Trainer(cfg, tmp_path / "group", seeds=[0, 1]).run()
    with pytest.raises(InputError, match="holds a group of seeds"):
        Trainer(cfg, tmp_path / "group").run(resume=True)
    assert "seeds" in json.loads((tmp_path / "group" / "summary.json").read_text())  # untouched
    assert "seeds" not in json.loads((tmp_path / "solo" / "summary.json").read_text())


def test_the_cli_names_the_seeds_a_group_directory_holds(tmp_path, capsys):
    out = tmp_path / "g"
    argv = ["train", "--env", "pp-5x5", "--iterations", "1", "--num-envs", "8", "--frames-per-batch", "128",
            "--segments-per-minibatch", "4", "--eval-episodes", "4", "--demo-timesteps", "300", "--out",
            str(out), "--no-progress", "--seeds"]
    assert main(argv + ["0", "1", "2"]) == 0
    capsys.readouterr()
    assert main(argv + ["0", "2", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds a group of seeds [0, 1, 2], not [0, 2]: resume it with --seeds 0 1 2" in err
