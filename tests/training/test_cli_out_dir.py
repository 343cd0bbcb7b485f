"""``mixture train --out DIR`` never writes over a run of another kind: a group over a solo run, a solo run
over a group, a new group over a member directory that holds a solo run (each would replace the other's
summary.json or checkpoints and hide it from ``mixture eval`` / ``plot``)."""

from __future__ import annotations

import pytest
import torch

from mixture.cli import main


class _Started(Exception):
    pass


@pytest.fixture
def no_training(monkeypatch):
    """``mixture train`` raises ``_Started`` where it would build its Trainer (after every check)."""
    import mixture.training.trainer as trainer

    def started(*args, **kwargs):
        raise _Started

    monkeypatch.setattr(trainer, "Trainer", started)


def _solo(d, group=None):
    """A solo run's files in ``d`` (or a member's of ``group``)."""
    (d / "checkpoints").mkdir(parents=True)
    (d / "config.json").write_text("{}")
    (d / "metrics.csv").write_text("iteration\n0\n")
    state = {"iteration": 3} | ({"group": {"dir": str(group), "seeds": [0, 1]}} if group else {})
    torch.save(state, d / "checkpoints" / "last.pt")


def _snapshot(root):
    return {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _train(out, *extra):
    return main(["train", "--env", "pp-5x5", "--algo", "mixture", "--out", str(out), "--no-progress", *extra])


def test_a_group_is_not_started_over_a_solo_run(tmp_path, no_training, capsys):
    _solo(tmp_path / "solo")
    before = _snapshot(tmp_path)
    assert _train(tmp_path / "solo", "--seeds", "0", "1") == 2
    assert "holds a solo run" in capsys.readouterr().err
    assert _snapshot(tmp_path) == before


def test_a_solo_run_is_not_started_over_a_group(tmp_path, no_training, capsys):
    g = tmp_path / "grp"
    for s in (0, 1):
        _solo(g / f"seed_{s}", group=g)
    (g / "checkpoints").mkdir()
    torch.save({"seeds": [0, 1]}, g / "checkpoints" / "group.pt")
    before = _snapshot(tmp_path)
    for extra in ((), ("--resume",)):
        assert _train(g, "--seed", "0", *extra) == 2
        assert "holds a group of seeds" in capsys.readouterr().err
    assert _snapshot(tmp_path) == before


def test_a_new_group_is_not_started_over_a_member_dir_holding_a_solo_run(tmp_path, no_training, capsys):
    _solo(tmp_path / "grp" / "seed_1")
    before = _snapshot(tmp_path)
    for extra in ((), ("--resume",)):
        assert _train(tmp_path / "grp", "--seeds", "0", "1", *extra) == 2
        assert "seed_1 holds a solo run" in capsys.readouterr().err
    assert _snapshot(tmp_path) == before


def test_runs_of_the_same_kind_still_start_and_resume(tmp_path, no_training, capsys):
    _solo(tmp_path / "solo")
    assert _train(tmp_path / "solo", "--seed", "0") == 2  # a run without --resume: refused, as before
    assert "already holds a run; pass --resume" in capsys.readouterr().err
    with pytest.raises(_Started):
        _train(tmp_path / "solo", "--seed", "0", "--resume")
    g = tmp_path / "grp"
    for s in (0, 1):  # a group killed after its first checkpoint: its members are its own
        _solo(g / f"seed_{s}", group=g)
    (g / "checkpoints").mkdir()
    torch.save({"seeds": [0, 1]}, g / "checkpoints" / "group.pt")
    with pytest.raises(_Started):
        _train(g, "--seeds", "0", "1", "--resume")
    with pytest.raises(_Started):  # a member whose group never wrote group.pt: nothing of a solo run to keep
        (g / "checkpoints" / "group.pt").unlink()
        _train(g, "--seeds", "0", "1")
    with pytest.raises(_Started):
        _train(tmp_path / "fresh", "--seeds", "0", "1")


def test_seed_and_seeds_together_and_zero_eval_episodes_are_refused(tmp_path, no_training, capsys):
    assert _train(tmp_path / "x", "--seed", "1", "--seeds", "0", "1") == 2  # --seed was ignored before
    assert "give --seed S or --seeds S1 S2 ..., not both" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "x"), "--episodes", "0"]) == 2
    assert "--episodes must be a positive integer; got 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
