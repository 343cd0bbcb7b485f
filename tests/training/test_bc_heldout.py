"""``bc_heldout_steps`` (``mixture train --bc-heldout-steps N``): at every evaluation the BC loss on fresh
expert demonstrations the run never trains on, and on as many of its training segments; the training itself
is left untouched."""

from __future__ import annotations

import json

import pytest
import torch
from trainopts import TINY

from mixture.data import generate_demos
from mixture.data.segments import split_segments
from mixture.errors import InputError
from mixture.objectives import BCLoss
from mixture.training import trainer as trainer_mod
from mixture.training.config import make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import HELDOUT_DEMO_SEED, Trainer, load_run

SMALL = TINY | {"width": 16}
PROBE = ("bc_train_loss", "bc_heldout_loss")
HELD = 200


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in PROBE + ("env_steps_per_s",)} for r in rows]


def test_the_probe_logs_both_losses_and_leaves_training_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(trainer_mod, "PROBE_CHUNK", 3)  # several chunks: their weighting is exercised
    Trainer(make_config("fc-5x5", "mixture", seed=0, **SMALL), tmp_path / "plain").run()
    cfg = make_config("fc-5x5", "mixture", seed=0, bc_heldout_steps=HELD, **SMALL)
    tr = Trainer(cfg, tmp_path / "probed")
    tr.run()
    probed = read_metrics(tmp_path / "probed" / "metrics.csv")
    # same losses, rewards and evaluations with and without the probe: it draws nothing, changes nothing
    assert _strip(probed) == _strip(read_metrics(tmp_path / "plain" / "metrics.csv"))
    evaluated = [r for r in probed if "episode_len_mean" in r]
    assert len(evaluated) == 3 and all(set(PROBE) <= r.keys() for r in evaluated)
    assert not any(set(PROBE) & r.keys() for r in probed if "episode_len_mean" not in r)

    # the last row, recomputed independently: the held-out set generated directly, every segment in one call
    _, policy, _ = load_run(tmp_path / "probed", "last")
    nll = BCLoss(policy)
    held = split_segments(generate_demos("fc-5x5", HELD, seed=HELDOUT_DEMO_SEED), cfg.segment_len)
    train = split_segments(tr.demos, cfg.segment_len)[: held.shape[0]]
    with torch.no_grad():
        want = {"bc_heldout_loss": nll(held)["loss_bc"].item(), "bc_train_loss": nll(train)["loss_bc"].item()}
    for key, value in want.items():
        assert probed[-1][key] == pytest.approx(value, rel=1e-5), key
    summary = json.loads((tmp_path / "probed" / "summary.json").read_text())
    assert summary["bc_heldout_loss"] == pytest.approx(want["bc_heldout_loss"], rel=1e-5)
    # the held-out episodes are not the training ones
    assert not torch.equal(held["perception", "observation"][:4], train["perception", "observation"][:4])


def test_a_group_probes_each_seed_as_its_solo_run(tmp_path):
    cfg = make_config("pp-5x5", "mixture", seed=0, bc_heldout_steps=HELD, **SMALL)
    Trainer(cfg, tmp_path / "group", seeds=[0, 1]).run()
    for s in (0, 1):
        Trainer(make_config("pp-5x5", "mixture", seed=s, bc_heldout_steps=HELD, **SMALL),
                tmp_path / f"solo{s}").run()
        group = read_metrics(tmp_path / "group" / f"seed_{s}" / "metrics.csv")
        solo = read_metrics(tmp_path / f"solo{s}" / "metrics.csv")
        for g, o in zip(group, solo):
            for key in PROBE:
                assert (key in g) == (key in o)
                if key in o:
                    assert g[key] == pytest.approx(o[key], rel=1e-4), (s, key)


def test_the_probe_is_refused_where_it_has_nothing_to_score(tmp_path):
    with pytest.raises(InputError, match="bc_heldout_steps must be a non-negative integer"):
        make_config("pp-5x5", "mixture", bc_heldout_steps=-5)
    with pytest.raises(InputError, match="needs the generated expert set, not demos="):
        make_config("pp-5x5", "mixture", bc_heldout_steps=100, demos="some/set")
    with pytest.raises(InputError, match="algorithm 'marl' with bc 'none' uses none"):
        Trainer(make_config("pp-5x5", "marl", seed=0, bc_heldout_steps=HELD, **SMALL), tmp_path / "marl")


def test_the_benchmarks_per_group_nll_adds_up_to_the_bc_loss():
    """``benchmarks/bc_heldout.py --per-group``: each group's NLL per agent-step times its agents sums to
    ``loss_bc`` (every agent of a step shares its mask), and the burning / clear split averages back to the
    group's NLL with the share of burning agent-steps counted from the label directly. (A policy evaluated
    outside the loss's recurrent mode runs every step from a zero state and fails the first check.)"""
    import sys
    from pathlib import Path

    from mixture.data.segments import MASK_KEY
    from mixture.envs import resolve
    from mixture.modules import make_policy

    bench = Path(__file__).resolve().parents[2] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        import bc_heldout
    finally:
        sys.path.remove(str(bench))
    torch.manual_seed(0)
    spec = resolve("fc-5x5", own_cell_fire_label=True)
    policy = make_policy(spec, 16)
    segs = split_segments(generate_demos("fc-5x5", 300, seed=0, own_cell_fire_label=True), 8)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(20):  # a little cloning, so that the policy's outputs depend on the history
        opt.zero_grad()
        BCLoss(policy)(segs)["loss_bc"].backward()
        opt.step()
    got = bc_heldout.nll_by_group(policy, segs, chunk=7)
    with torch.no_grad():
        want = BCLoss(policy)(segs)["loss_bc"].item()
    n = {g: segs.get((g, "action")).shape[-1] for g in ("perception", "action")}
    assert sum(n[g] * got[g] for g in n) == pytest.approx(want, rel=1e-5)
    mask = segs.get(MASK_KEY).float().unsqueeze(-1)
    burning = segs.get(("action", "own_cell_fire")).reshape(mask.shape[:2] + (n["action"],)).float()
    share = float((burning * mask).sum() / (mask.expand_as(burning)).sum())
    assert 0 < share < 1
    mixed = share * got["action|burning"] + (1 - share) * got["action|clear"]
    assert mixed == pytest.approx(got["action"], rel=1e-5)
